"""One real local Ray instance (2 CPUs, loopback, no dashboard) for the whole test session: starting Ray costs
seconds, so the Ray test modules share it (import `ray_cluster` into a test module). Ray must be installed
(the `test` extra has it): these tests fail, not skip, without it."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def ray_cluster():
    import ray

    if ray.is_initialized():  # each module that imports this fixture holds its own copy: the first one starts Ray
        yield ray
        return
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False)
    yield ray
    ray.shutdown()
