"""A Ray session for one command: `--ray local` starts a private instance sized to this machine (loopback
only, no dashboard) and stops it at the end; `--ray auto` or `--ray HOST:PORT` joins an existing cluster."""

from __future__ import annotations

import logging
import os
import socket
from contextlib import contextmanager
from typing import Any, Iterator

from loss_slam_cli.errors import UsageError

INSTALL_HINT = "pip install 'loss-slam[ray]'"
LOCAL = "local"
RAY_HELP = "Run on Ray: alone or local (a Ray instance on this machine, one worker per core), auto (the cluster this machine joined with `ray start`) or HOST:PORT of a cluster's head. Needs " + INSTALL_HINT + "."


def require_ray(flag: str = "--ray") -> Any:
    """The ray module, or a one-line error saying what to install."""
    try:
        import ray
    except ImportError:
        raise UsageError(f"{flag} needs Ray, which is not installed: {INSTALL_HINT}") from None
    return ray


@contextmanager
def ray_session(address: str, num_cpus: int | None = None) -> Iterator[Any]:
    """Yields the ray module, connected. An already initialised Ray (a caller's, a test's) is used as it is."""
    ray = require_ray()
    if ray.is_initialized():
        yield ray
        return
    quiet = dict(log_to_driver=False, logging_level=logging.WARNING)
    try:
        if address == LOCAL:
            cpus = num_cpus or os.cpu_count() or 1
            ray.init(num_cpus=cpus, include_dashboard=False, _node_ip_address="127.0.0.1", **quiet)
        else:
            _check_reachable(address)
            ray.init(address=address, **quiet)
    except (ConnectionError, ValueError, RuntimeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UsageError(f"--ray {address}: cannot start or join Ray: {first}") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """A HOST:PORT head nothing answers on is an error in seconds (ray.init retries it for minutes)."""
    host, sep, port = address.rpartition(":")
    if "://" in address or not sep or not port.isdigit():
        return  # auto, ray://... : Ray's own
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise UsageError(f"--ray {address}: no Ray head answers there ({exc.strerror or exc})") from None


def cluster_cpus(ray: Any) -> int:
    return int(ray.cluster_resources().get("CPU", 1))
