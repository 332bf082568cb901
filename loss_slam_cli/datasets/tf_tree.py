"""A TF buffer with tf2's semantics, filled from a recording's /tf and /tf_static.

Each frame has at most one parent; an edge parent -> child holds T_parent_child, either static (one
transform for all time) or dynamic (stamped samples). `lookup(target, source, t)` is tf2's
lookupTransform: T_target_source (maps points in `source` to `target`) through the common ancestor of
the two frames, each dynamic edge interpolated at t between its two nearest samples (linear
translation, slerp rotation). A stamp before the first or after the last sample of an edge (beyond
`end_tolerance`), or inside a gap between samples longer than `max_gap`, is an extrapolation: TfError.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from loss_slam_cli.transforms import invert, tq_to_poses

END_TOLERANCE = 0.02  # s past an edge's first / last sample still served by that sample
MAX_GAP = 1.0  # s between two samples of an edge; a stamp inside a longer gap is not interpolated


class TfError(ValueError):
    """A lookup the buffer cannot serve; callers add the file and topic."""


@dataclass
class _Edge:
    parent: str
    child: str
    static: bool
    stamps: list[float] = field(default_factory=list)
    translations: list[list[float]] = field(default_factory=list)
    quaternions: list[list[float]] = field(default_factory=list)
    _arrays: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def add(self, stamp: float, translation: list[float], quaternion: list[float]) -> None:
        self.stamps.append(stamp)
        self.translations.append(translation)
        self.quaternions.append(quaternion)
        self._arrays = None

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._arrays is None:
            t = np.asarray(self.stamps, dtype=float)
            order = np.argsort(t, kind="stable")
            q = np.asarray(self.quaternions, dtype=float)[order]
            # one hemisphere along the samples, so slerp takes the short way between neighbours
            for k in range(1, len(q)):
                if np.dot(q[k - 1], q[k]) < 0:
                    q[k] = -q[k]
            self._arrays = (t[order], np.asarray(self.translations, dtype=float)[order], q)
        return self._arrays

    def at(self, stamps: np.ndarray, end_tolerance: float, max_gap: float, strict: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(N,4,4) T_parent_child at the stamps and which were served; strict: TfError naming the first
        stamp it cannot serve."""
        t, p, q = self.arrays()
        if self.static:
            return np.repeat(tq_to_poses(p[-1:], q[-1:]), len(stamps), axis=0), np.ones(len(stamps), dtype=bool)
        k = np.searchsorted(t, stamps, side="right")
        lo, hi = np.clip(k - 1, 0, len(t) - 1), np.clip(k, 0, len(t) - 1)
        before = stamps < t[0] - end_tolerance
        after = stamps > t[-1] + end_tolerance
        gap = (t[hi] - t[lo] > max_gap) & (k > 0) & (k < len(t))
        bad = before | after | gap
        if bad.any() and strict:
            i = int(np.argmax(bad))
            why = (f"lies inside a {t[hi[i]] - t[lo[i]]:.3f} s gap between samples (more than {max_gap:g} s)"
                   if gap[i] else f"is outside the buffer [{t[0]:.6f}, {t[-1]:.6f}]")
            raise TfError(f"{self.parent} -> {self.child}: stamp {stamps[i]:.6f} {why}")
        span = t[hi] - t[lo]
        w = np.where(span > 0, (stamps - t[lo]) / np.where(span > 0, span, 1.0), 0.0).clip(0.0, 1.0)
        translation = p[lo] + w[:, None] * (p[hi] - p[lo])
        return tq_to_poses(translation, _slerp(q[lo], q[hi], w)), ~bad


def _slerp(q0: np.ndarray, q1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Row-wise slerp of unit quaternions (x y z w, same hemisphere) at weights w."""
    dot = np.clip(np.sum(q0 * q1, axis=1), -1.0, 1.0)
    theta = np.arccos(dot)
    small = theta < 1e-9
    sin = np.where(small, 1.0, np.sin(theta))
    a = np.where(small, 1.0 - w, np.sin((1.0 - w) * theta) / sin)
    b = np.where(small, w, np.sin(w * theta) / sin)
    out = a[:, None] * q0 + b[:, None] * q1
    return out / np.linalg.norm(out, axis=1, keepdims=True)


class TfBuffer:
    """Frames and their parent edges; `lookup` composes chains of any length."""

    def __init__(self, end_tolerance: float = END_TOLERANCE, max_gap: float = MAX_GAP):
        self.end_tolerance, self.max_gap = end_tolerance, max_gap
        self._edges: dict[str, _Edge] = {}  # by child frame

    def add(self, parent: str, child: str, stamp: float, translation: list[float], quaternion: list[float],
            static: bool) -> None:
        """One transform T_parent_child; a child that changes parent keeps its first one (tf2 warns and re-parents)."""
        edge = self._edges.get(child)
        if edge is None or (edge.static and not static and edge.parent != parent):
            edge = self._edges[child] = _Edge(parent, child, static)
        if edge.parent != parent:
            return
        if static:  # a re-published static transform replaces the old one
            edge.stamps, edge.translations, edge.quaternions = [], [], []
        edge.add(stamp, translation, quaternion)

    def __bool__(self) -> bool:
        return bool(self._edges)

    @property
    def frames(self) -> list[str]:
        names = set(self._edges) | {e.parent for e in self._edges.values()}
        return sorted(names)

    def has_frame(self, frame: str) -> bool:
        return frame in self._edges or any(e.parent == frame for e in self._edges.values())

    def edges(self) -> list[dict]:
        """parent, child, static, samples, rate_hz per edge (for `info`)."""
        out = []
        for child in sorted(self._edges):
            e = self._edges[child]
            t = e.arrays()[0]
            span = float(t[-1] - t[0]) if len(t) > 1 else 0.0
            rate = (len(t) - 1) / span if not e.static and span > 0 else None
            out.append({"parent": e.parent, "child": child, "static": e.static, "samples": len(t), "rate_hz": rate})
        return out

    def parent(self, frame: str) -> str | None:
        edge = self._edges.get(frame)
        return edge.parent if edge else None

    def dynamic_children(self, frame: str) -> list[str]:
        """The frames with a dynamic (/tf) edge from `frame`."""
        return sorted(c for c, e in self._edges.items() if e.parent == frame and not e.static)

    def connected(self, a: str, b: str) -> bool:
        try:
            self.chain(a, b)
        except TfError:
            return False
        return True

    def sample_stamps(self, target: str, source: str) -> np.ndarray:
        """The sorted stamps of every sample of the chain's dynamic edges (empty when all static)."""
        up_source, up_target = self.chain(target, source)
        stamps = [self._edges[c].arrays()[0] for c in up_source[:-1] + up_target[:-1] if not self._edges[c].static]
        return np.unique(np.concatenate(stamps)) if stamps else np.zeros(0)

    def _ancestry(self, frame: str) -> list[str]:
        chain = [frame]
        while chain[-1] in self._edges and len(chain) <= len(self._edges):
            chain.append(self._edges[chain[-1]].parent)
        return chain

    def chain(self, target: str, source: str) -> tuple[list[str], list[str]]:
        """(source .. ancestor, target .. ancestor) frame paths; TfError when the frames do not connect."""
        for frame in (target, source):
            if not self.has_frame(frame):
                raise TfError(f"no frame {frame!r} in the TF tree (frames: {', '.join(self.frames) or 'none'})")
        up_source, up_target = self._ancestry(source), self._ancestry(target)
        common = next((f for f in up_source if f in up_target), None)
        if common is None:
            raise TfError(
                f"no TF chain from {target} to {source}: {target} is under {up_target[-1]}, {source} under "
                f"{up_source[-1]}, two separate trees (frames: {', '.join(self.frames)})"
            )
        return up_source[: up_source.index(common) + 1], up_target[: up_target.index(common) + 1]

    def _to_ancestor(self, path: list[str], stamps: np.ndarray, strict: bool) -> tuple[np.ndarray, np.ndarray]:
        """T_ancestor_frame along `path` (frame first, ancestor last) at each stamp, and which were served."""
        T = np.tile(np.eye(4), (len(stamps), 1, 1))
        ok = np.ones(len(stamps), dtype=bool)
        for child in path[:-1]:
            edge, served = self._edges[child].at(stamps, self.end_tolerance, self.max_gap, strict)
            T, ok = edge @ T, ok & served
        return T, ok

    def lookup(self, target: str, source: str, stamps: np.ndarray | float) -> np.ndarray:
        """T_target_source at each stamp ((N,4,4), or (4,4) for a scalar stamp); TfError past the buffer."""
        scalar = np.ndim(stamps) == 0
        T, _ = self.lookup_where(target, source, np.atleast_1d(np.asarray(stamps, dtype=float)), strict=True)
        return T[0] if scalar else T

    def lookup_where(self, target: str, source: str, stamps: np.ndarray, strict: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(N,4,4) T_target_source and a mask of the stamps the buffer serves (the others are undefined)."""
        t = np.asarray(stamps, dtype=float)
        up_source, up_target = self.chain(target, source)
        T_target, ok_target = self._to_ancestor(up_target, t, strict)
        T_source, ok_source = self._to_ancestor(up_source, t, strict)
        return invert(T_target) @ T_source, ok_target & ok_source

    def is_static(self, target: str, source: str) -> bool:
        up_source, up_target = self.chain(target, source)
        return all(self._edges[c].static for c in up_source[:-1] + up_target[:-1])

    def span(self, target: str, source: str) -> tuple[float, float]:
        """The time range every dynamic edge of the chain covers (-inf, inf when all static)."""
        up_source, up_target = self.chain(target, source)
        lo, hi = -np.inf, np.inf
        for c in up_source[:-1] + up_target[:-1]:
            e = self._edges[c]
            if not e.static:
                t = e.arrays()[0]
                lo, hi = max(lo, float(t[0])), min(hi, float(t[-1]))
        return lo, hi

    def describe_chain(self, target: str, source: str) -> str:
        up_source, up_target = self.chain(target, source)
        return " -> ".join(up_target + up_source[::-1][1:])
