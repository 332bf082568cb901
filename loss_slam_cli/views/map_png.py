"""map.png: a true top view of a run - ground truth, odometry and estimate, landmarks with 95 % ellipses,
the sim's ground-truth objects, start and end marks.

The plane is the plane of motion (`frames.map_plane`: gravity where the dataset knows it, else PCA of the
trajectory, else the cameras' mean up axis), so a camera-frame recording shows from above, not from the
side. Runs compared side by side get one plane and one extent (`shared_view`), so their maps share a scale.
"""

from __future__ import annotations

import io
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from loss_slam_cli.atomic import write_bytes_atomic
from loss_slam_cli.trajectory import Trajectory
from loss_slam_cli.views.frames import MapPlane, groundtruth_to_run, map_plane, transform_points
from loss_slam_cli.views.run_folder import GroundTruthObject, Landmark, RunFolder

ELLIPSE_SCALE = float(np.sqrt(5.991))  # 95 % of a 2-D Gaussian
MARGIN = 0.05  # of the larger side, around the drawn content


@dataclass(frozen=True)
class MapLayers:
    """Everything a top view draws, in the run's frame."""

    trajectory: Trajectory
    odometry: Trajectory | None = None
    groundtruth: Trajectory | None = None  # already mapped into the run's frame
    landmarks: Sequence[Landmark] = ()
    objects: Sequence[tuple[GroundTruthObject, np.ndarray]] = ()  # (object, its 8 corners in the run's frame)
    gravity_up: np.ndarray | None = None
    title: str = "map"
    backend: str = ""


@dataclass(frozen=True)
class MapView:
    """The plane and the window: one per comparison, so every map of it has the same scale."""

    plane: MapPlane
    extent: tuple[float, float, float, float]  # u_min, u_max, v_min, v_max in metres


def layers_of_run(run: RunFolder, groundtruth: Trajectory | None = None) -> MapLayers:
    """A run folder's layers; ground truth and objects are moved into the run's frame (first keyframe)."""
    gt = groundtruth if groundtruth is not None else run.groundtruth
    anchor = run.odometry if run.odometry is not None else run.trajectory
    T = groundtruth_to_run(gt, anchor)
    mapped_gt = Trajectory.from_poses(gt.timestamps, T @ gt.poses()) if T is not None and gt is not None else None
    objects: list[tuple[GroundTruthObject, np.ndarray]] = []
    gravity = None
    if run.objects is not None and T is not None:
        objects = [(o, transform_points(T, o.corners())) for o in run.objects]
        gravity = T[:3, :3] @ np.array([0.0, 0.0, 1.0])  # the sim's world is z up
    backend = str((run.report or {}).get("backend", ""))
    return MapLayers(run.trajectory, run.odometry, mapped_gt, run.landmarks, objects, gravity, run.name, backend)


def _content(layers: MapLayers) -> np.ndarray:
    parts = [layers.trajectory.positions]
    for extra in (layers.odometry, layers.groundtruth):
        if extra is not None and len(extra):
            parts.append(extra.positions)
    parts += [np.array([lm.position for lm in layers.landmarks]).reshape(-1, 3)]
    parts += [corners for _, corners in layers.objects]
    return np.concatenate(parts)


def shared_view(all_layers: Sequence[MapLayers]) -> MapView:
    """One plane (from the first run) and one square-ish window holding every run's content."""
    first = all_layers[0]
    plane = map_plane(first.trajectory, first.gravity_up)
    uv = np.concatenate([plane.project(_content(layers)) for layers in all_layers])
    low, high = uv.min(axis=0), uv.max(axis=0)
    pad = MARGIN * max(float(np.max(high - low)), 1e-3)
    return MapView(plane, (low[0] - pad, high[0] + pad, low[1] - pad, high[1] + pad))


def _ellipse(ax, centre: np.ndarray, covariance: np.ndarray) -> None:
    from matplotlib.patches import Ellipse

    values, vectors = np.linalg.eigh(covariance)
    values = np.clip(values, 0.0, None)
    angle = float(np.degrees(np.arctan2(vectors[1, 1], vectors[0, 1])))
    width, height = 2 * ELLIPSE_SCALE * np.sqrt(values[1]), 2 * ELLIPSE_SCALE * np.sqrt(values[0])
    _add(ax, Ellipse(tuple(centre), width, height, angle=angle, fill=False, color="tab:red", lw=0.7))


def _add(ax, patch) -> None:
    """ax.add_patch without its update of the data limits (the view's extent is set, and the limits'
    update per patch is a tenth of the drawing's time)."""
    ax.add_artist(patch)


def _turn(o, a, b) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _footprint(uv: np.ndarray) -> np.ndarray:
    """Convex hull (counter-clockwise) of projected corners."""
    points = sorted(set(map(tuple, np.round(uv, 9))))
    if len(points) < 3:
        return np.array(points)

    def half(seq):
        out: list = []
        for p in seq:
            while len(out) >= 2 and _turn(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(points), half(points[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _path(ax, plane: MapPlane, traj: Trajectory, **style) -> None:
    uv = plane.project(traj.positions)
    ax.plot(uv[:, 0], uv[:, 1], **style)


def draw_map(ax, layers: MapLayers, view: MapView) -> None:
    from matplotlib.patches import Polygon

    plane = view.plane
    for obj, corners in layers.objects:
        hull = _footprint(plane.project(corners))
        _add(ax, Polygon(hull, closed=True, fc="0.85", ec="0.35", lw=0.6, zorder=1))
        top = hull[np.argmax(hull[:, 1])]  # the id above the footprint, clear of the landmark drawn inside
        ax.annotate(str(obj.id), top, xytext=(0, 2), textcoords="offset points", fontsize=6, color="0.25",
                    ha="center", va="bottom", zorder=2)
    if layers.objects:
        _add(ax, Polygon(np.zeros((3, 2)), fc="0.85", ec="0.35", lw=0.6, label=f"ground-truth objects ({len(layers.objects)})"))
    if layers.groundtruth is not None:
        _path(ax, plane, layers.groundtruth, color="0.45", lw=1.0, ls="--", label="ground truth", zorder=3)
    if layers.odometry is not None:
        _path(ax, plane, layers.odometry, color="tab:orange", lw=0.8, label="odometry", zorder=3)
    label = f"{layers.backend.upper()} estimate" if layers.backend else "estimate"
    _path(ax, plane, layers.trajectory, color="tab:blue", lw=1.3, label=label, zorder=4)
    uv = plane.project(layers.trajectory.positions)
    ax.plot(*uv[0], marker="o", ms=7, color="tab:green", mec="k", ls="none", label="start", zorder=6)
    ax.plot(*uv[-1], marker="s", ms=7, color="tab:purple", mec="k", ls="none", label="end", zorder=6)
    if layers.landmarks:
        P = plane.project(np.array([lm.position for lm in layers.landmarks]))
        ax.scatter(P[:, 0], P[:, 1], s=14, color="tab:red", zorder=5, label=f"landmarks ({len(P)}, 95 % ellipses)")
        for lm, centre in zip(layers.landmarks, P):
            _ellipse(ax, centre, plane.project_covariance(lm.covariance))
    u0, u1, v0, v1 = view.extent
    ax.set_xlim(u0, u1)
    ax.set_ylim(v0, v1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("along the main direction of motion [m]")
    ax.set_ylabel("across it [m]")
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize=7)
    plane_name = {"gravity": "gravity-up", "motion": "plane of motion", "camera": "cameras' up axis"}[plane.source]
    ax.set_title(f"{layers.title}: top view ({plane_name})", fontsize=9)


def import_matplotlib_in_background() -> threading.Thread:
    """Start importing what drawing needs (matplotlib's figure, Agg canvas, patches: ~1.3 s of CPU on a 2-core
    machine) on a daemon thread, for a caller that draws a map at the end of a long run: the map then does not
    wait for the import. An import that fails there fails again, with its message, where the map is drawn."""

    def load() -> None:
        try:
            import matplotlib.backends.backend_agg  # noqa: F401
            import matplotlib.figure  # noqa: F401
            import matplotlib.layout_engine  # noqa: F401
            import matplotlib.patches  # noqa: F401
        except Exception:  # noqa: BLE001 - said where the map is drawn
            pass

    thread = threading.Thread(target=load, name="loss-slam-import-matplotlib", daemon=True)
    thread.start()
    return thread


def map_png_bytes(layers: MapLayers, view: MapView | None = None, dpi: int = 110) -> bytes:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    view = view or shared_view([layers])
    fig = Figure(figsize=(7.5, 6.5), dpi=dpi, layout="none")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    draw_map(ax, layers, view)
    _lay_out_once(fig, ax)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    return buffer.getvalue()


def _lay_out_once(fig, ax) -> None:
    """The constrained layout and the legend's best place, each computed once, then fixed.

    A figure with a layout engine is drawn twice by savefig (once to lay it out) and the engine and the
    legend's search for its best place (every drawn vertex and label against nine boxes) run at each draw:
    most of the drawing's time. The legend sits inside the axes, so the layout runs without it."""
    from matplotlib.layout_engine import ConstrainedLayoutEngine

    legend = ax.get_legend()
    legend.set_in_layout(False)
    ConstrainedLayoutEngine().execute(fig)
    legend.set_in_layout(True)
    ax.apply_aspect()  # as the draw will: the box shrinks to equal scales, and the legend's place with it
    renderer = fig.canvas.get_renderer()
    box = legend.get_window_extent(renderer)  # placed at its best
    axes = ax.get_window_extent(renderer)
    legend.set_loc(((box.x0 - axes.x0) / axes.width, (box.y0 - axes.y0) / axes.height))


def write_map_png(
    run_dir: str | Path,
    out: str | Path | None = None,
    *,
    groundtruth: Trajectory | None = None,
    view: MapView | None = None,
) -> Path:
    """Draw RUN/map.png (or `out`) from the run folder; `groundtruth` overrides the dataset's."""
    run = RunFolder(Path(run_dir))
    target = Path(out) if out is not None else run.layout.map_png
    write_bytes_atomic(target, map_png_bytes(layers_of_run(run, groundtruth), view))
    return target


def write_map_pngs(run_dirs: Sequence[str | Path]) -> list[Path]:
    """RUN/map.png of each run, with one plane and one scale for all (the first run's plane)."""
    runs = [RunFolder(Path(r)) for r in run_dirs]
    layers = [layers_of_run(r) for r in runs]
    view = shared_view(layers)
    paths = []
    for run, lay in zip(runs, layers):
        paths.append(run.layout.map_png)
        write_bytes_atomic(paths[-1], map_png_bytes(lay, view))
    return paths
