"""Typed configuration, one section per stage; defaults are the paper's.

A TOML file (`--config FILE`) may hold any of the sections below, e.g.

    [segment]
    saliency_threshold = 0.11

Precedence: defaults < config file < command-line flags. `loss-slam dump-config` prints the defaults.
Each stage adds its own fields to its section here.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, TypeVar

from loss_slam_cli.errors import ConfigError


@dataclass
class DatasetConfig:
    format: str = "auto"  # auto | tum | rosbag1 | rosbag2 | mcap
    rgb_topic: str = ""
    depth_topic: str = ""
    camera_info_topic: str = ""
    odometry_topic: str = ""
    groundtruth_topic: str = ""
    sync_tolerance: float = 0.02  # s, RGB <-> depth <-> odometry association
    intrinsics: list[float] = field(default_factory=list)  # fx, fy, cx, cy; empty = from the source
    odometry_frames: str = ""  # "PARENT,CHILD" when odometry_topic is a /tf topic
    groundtruth_frames: str = ""  # "PARENT,CHILD" when groundtruth_topic is a /tf topic
    # "PARENT[,CHILD]": ground truth is the TF chain PARENT -> CHILD (default CHILD: the camera frame); empty = auto
    groundtruth_frame: str = ""
    typestore: str = ""  # ROS2 bags without embedded definitions: e.g. ROS2_HUMBLE; empty = from the bag's ros_distro
    depth_scale: float = 0.0  # stored depth units per metre; 0 = from the encoding (16UC1 1000, TUM PNG 5000, 32FC1 1)
    max_depth: float = 10.0  # m; farther depth is "no reading" in every stage
    odom_frame: str = "odom"  # TF odometry: the chain odom_frame -> camera frame
    camera_frame: str = ""  # the camera's TF frame; empty = the RGB images' header frame_id
    extrinsics: list[float] = field(default_factory=list)  # T_base_cam x,y,z,qx,qy,qz,qw; empty = from the TF tree


@dataclass
class ExtractConfig:
    """Fields at 0 / empty take the preset's value (`paper`: the paper's; `fast`: for CPU robots);
    `loss-slam extract` records the resolved values in the feature-store manifest."""

    encoder: str = "auto"  # dino_vits8 where its weights are at hand (or --download), else the offline default
    weights: str = ""  # a weights file; empty = the torch hub cache
    download: bool = False  # fetch official DINO weights when none are local
    preset: str = "paper"  # paper | fast
    load_size: int = 0  # smaller image side after resizing (paper: 350)
    stride: int = 0  # descriptor stride in pixels at load size (paper: 4)
    layer: int = -1  # block of the descriptor facet; negative counts from the end (-1 = 11 for ViT-S/B)
    facet: str = "key"  # key | query | value | token
    saliency_heads: list[int] = field(default_factory=list)  # CLS-attention heads averaged (paper: 0, 2, 4, 5)
    saliency_layer: int = -1  # block of the CLS attention
    saliency_scale: float = 0.0  # saliency image size / load size (paper: 0.5, the "low-res" pass)
    saliency_stride: int = 0  # stride of the saliency pass (paper: 8)
    every: int = 0  # keyframe subsampling; 0 = auto (5 Hz when the source is faster)
    keyframe_rate: float = 5.0
    device: str = "cpu"  # cpu | cuda
    batch_size: int = 1
    dtype: str = "auto"  # auto | float32 | bfloat16 (auto: bfloat16 where the CPU / GPU has it natively)


@dataclass
class SegmentConfig:
    """Fields at 0 / -1 (nredo, threads, grabcut_iterations, grabcut_roi_margin) take the preset's value
    (segment/presets.py); any other value, the paper's included, is the user's and wins over the preset."""

    preset: str = "paper"  # authors | paper | fast
    k_max: int = 14
    elbow_ratio: float = 0.975
    elbow_pick: str = "stop"  # stop: the first k whose SSD ratio exceeds elbow_ratio (authors) | previous: k - 1
    train_every: int = 10
    train_min: int = 0  # 0 = off; N: the training stride lowered until >= N vectors (fast: a small grid)
    niter: int = 300
    nredo: int = 0  # k-means restarts; 0 = the preset's (authors, paper: 10; fast: 4)
    seed: int = 0
    # threads running the k-means restarts (each on one FAISS thread), the GrabCuts and keyframes at once (results
    # do not depend on it); 0 = the preset's (authors: 1; paper, fast: 2)
    threads: int = 0
    device: str = "cpu"  # cpu | cuda[:N]: where the k-means runs (slam --device sets it with the encoder's)
    saliency_threshold: float = 0.11
    erosion_kernel: int = 7
    grabcut_iterations: int = -1  # -1 = the preset's (authors: 5; paper, fast: 3)
    # 0 = GrabCut on the whole image (the authors'); N = on the mask's bbox grown by N px; -1 = the preset's
    # (authors: 0; paper, fast: 24)
    grabcut_roi_margin: int = -1
    min_area: int = 1000  # pixels at load size
    drop_border: bool = True
    save_masks: bool = False  # RUN/masks/frame_XXXXXX.png: uint16 instance ids (0 = none) at image size
    # paper / fast: move each point from the visible surface to the object's estimated centre (segment/lift.py);
    # off by default: on the benchmark worlds it made EM's APE worse (docs/segment.md)
    centre_points: bool = False
    external_detections: str = ""  # closed-set baseline: an external detector's JSON/JSONL file (docs/segment.md)
    num_classes: int = 0  # closed-set: one-hot size; 0 = from the file (num_classes, else max class_id + 1)
    min_score: float = 0.0  # closed-set: ignore detections scored below this
    max_time_diff: float = 0.02  # closed-set: s, matching the file's timestamps to frames


@dataclass
class SlamConfig:
    backend: str = "em"  # ml | mm | em
    odometry: str = "dataset"  # dataset | noisy-gt:M[:SEED] | PATH (TUM file)
    seed: int = 0  # seed of noisy-gt odometry when the spec has none
    geometric_only: bool = False
    detections: str = ""  # "" = RUN/detections.jsonl (made by extract + segment if missing) | oracle | PATH
    # data association (not published by the authors; chosen in docs/slam.md)
    # cosine-similarity gate on latents; "auto" = from the encoder's measured latent statistics in the
    # detections header (its false-match rate, docs/slam.md), 0.8 for the oracle's latents and unknown encoders
    alpha: float | str = "auto"
    # where the geometry is unambiguous (no candidate passes both gates, one landmark of the radius is inside the
    # Mahalanobis gate) a cosine under alpha but over this one does not veto it; "auto" = the 10 % quantile of
    # other-looking neighbours measured for the encoder, off without a measurement (the oracle's); "off"
    alpha_unambiguous: float | str = "auto"
    beta: float = 0.99  # chi-square (3 dof) probability of the Mahalanobis gate
    search_radius: float = 1.5  # m, candidate landmarks around the detection's predicted world point
    # landmark measurement noise: bearing pixel_sigma / f (rad), range range_sigma + range_sigma_quadratic * r^2;
    # "auto" = the spread measured for the detections' encoder, else 2 px and 0.02 m (docs/slam.md)
    pixel_sigma: float | str = "auto"  # px
    focal_length: float = 0.0  # px; 0 = from the detections header, else the dataset's intrinsics
    range_sigma: float | str = "auto"  # m
    range_sigma_quadratic: float = 0.01  # 1/m (with a given range_sigma or the fallback)
    # odometry between consecutive keyframes (dataset / TUM-file sources; noisy-gt uses its own known std)
    odometry_sigma_translation: float = 0.01  # m per keyframe step
    odometry_sigma_rotation: float = 0.005  # rad per keyframe step
    noisy_gt_base_std: float = 0.001  # noisy-gt:M adds N(0, (base * M)^2) per axis to each keyframe step
    odometry_max_gap: float = 1.0  # s; keyframes inside a longer odometry gap are skipped
    prior_sigma: float = 1e-4  # first pose prior, rad and m
    relinearize_threshold: float = 0.01
    relinearize_skip: int = 1
    grid_refresh_every: int = 20  # keyframes between full refreshes of the landmark spatial index
    # landmark lifecycle: tentative until confirm_observations detections (the first included) within
    # confirm_window s of the first; unconfirmed ones leave the map (docs/slam.md); 1 = confirmed at once
    confirm_observations: int = 2
    confirm_window: float = 2.0  # s
    # a discarded landmark stays dormant this long (s): a new landmark that matches it (latent gate and a
    # chi-square position gate) takes its detections back and confirms (an object seen once per lap); 0 = off
    revive_window: float = 12.0
    # duplicate merging: pairs within search_radius rarely seen side by side, the latent gate (alpha)
    # and a chi-square position gate on their joint marginal
    merge: bool = True
    merge_beta: float = 0.99  # chi-square (3 dof) probability of the position gate
    merge_every: int = 5  # keyframes between duplicate checks
    merge_max_co_observed: float = 0.5  # pairs seen side by side in more of their keyframes are two objects
    # m; closer pairs never seen side by side that pass the latent gate need not pass the position gate; 0 = off
    # (the default: such merges pulled the trajectory and merged neighbours, docs/slam.md)
    merge_part_extent: float = 0.0
    merge_coincident_extent: float = 0.05  # m; closer pairs never seen side by side need not pass the latent gate
    # ... nor pairs closer than this share of the smaller one's size (the median width of its detections' boxes);
    # 0 = off (the default: beside alpha_unambiguous it merged neighbours on a dev world, docs/slam.md)
    merge_coincident_share: float = 0.0
    map_png: bool = True
    # real-time replay of the streamed front end (pipeline/realtime.py): keyframes offered at the recording's
    # pace times realtime_rate; at most realtime_queue wait, a newer one replaces the oldest (which is skipped)
    realtime: bool = False
    realtime_rate: float = 1.0
    realtime_queue: int = 1


@dataclass
class EvalConfig:
    """`eval` (defaults = evo's; names in docs/eval.md)."""

    t_max_diff: float = 0.01  # s, nearest-timestamp association
    t_offset: float = 0.0  # s, added to the estimate's stamps
    pose_relation: str = "trans"  # trans | rot | rot-rad | rot-part | full | point-distance | point-distance-ratio
    align: bool = False  # SE(3) Umeyama (+ correct_scale: Sim(3))
    correct_scale: bool = False  # alone: scale only
    align_origin: bool = False
    n_to_align: int = -1  # first N matched poses for the Umeyama fit; -1 = all
    rpe: bool = False
    delta: float = 1.0
    delta_unit: str = "f"  # f (frames) | m (metres) | d (degrees) | r (radians)
    delta_tol: float = 0.1  # relative tolerance of all-pairs in m / d / r
    all_pairs: bool = False
    pairs_from_reference: bool = False


@dataclass
class TrainConfig:
    """`train-encoder`: DINO self-distillation of a small ViT (defaults sized for a CPU; see docs/encoders.md)."""

    embed_dim: int = 192
    depth: int = 4
    num_heads: int = 3
    patch_size: int = 8
    mlp_ratio: float = 4.0
    out_dim: int = 2048  # K, the number of prototypes
    head_hidden_dim: int = 1024
    head_bottleneck_dim: int = 256
    head_batchnorm: bool = False
    norm_last_layer: bool = True
    global_size: int = 64
    local_size: int = 32
    n_local: int = 6
    global_scale: list[float] = field(default_factory=lambda: [0.4, 1.0])
    local_scale: list[float] = field(default_factory=lambda: [0.05, 0.4])
    batch_size: int = 64
    steps: int = 3000
    warmup_steps: int = 200
    lr: float = 5e-4
    min_lr: float = 1e-6
    weight_decay: float = 0.04
    weight_decay_end: float = 0.4
    teacher_momentum: float = 0.996  # cosine schedule to 1
    teacher_temp: float = 0.04
    warmup_teacher_temp: float = 0.04
    warmup_teacher_temp_steps: int = 0
    student_temp: float = 0.1
    center_momentum: float = 0.9
    clip_grad: float = 3.0
    freeze_last_layer_steps: int = 100
    koleo_weight: float = 0.0  # DINOv2's KoLeo regulariser on the student's global-view CLS outputs; 0 = DINO
    image_side: int = 160  # training images are resized so their smaller side is this
    max_frames_per_source: int = 400
    seed: int = 0
    checkpoint_every: int = 50


@dataclass
class SimConfig:
    """`loss-slam sim`: the synthetic RGB-D world (docs/sim.md)."""

    seed: int = 0
    frames: int = 900  # keyframes (5 Hz) over all loops
    loops: int = 3
    width: int = 320
    height: int = 240
    objects: int = 20
    format: str = "tum"  # tum | rosbag1 | rosbag2 | mcap
    odom_noise: float = 1.0  # odometry.txt: std 0.001 x odom_noise per axis on each keyframe step
    camera_height: float = 0.7  # m
    image_noise: float = 2.0  # std of the RGB noise, 8-bit levels
    max_range: float = 6.0  # m; depth farther than this is a hole
    rate: float = 5.0  # frames per second; above 5 Hz oracle detections and masks are written at 5 Hz keyframes
    drive: float = 1.0  # fraction of the loops driven: `frames` cover this part of the drive, at the full drive's speed
    robot: str = ""  # bags as a robot records them: "" (camera poses) | tf (odom -> base_link on /tf) | odometry
    mocap: bool = False  # robot bags: ground truth as motion capture on /tf (world -> odom), not a /groundtruth topic
    room_texture: str = "plain"  # plain | photo (floors and walls from scikit-image's photographs; extra `photo`)


@dataclass
class Config:
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    extract: ExtractConfig = field(default_factory=ExtractConfig)
    segment: SegmentConfig = field(default_factory=SegmentConfig)
    slam: SlamConfig = field(default_factory=SlamConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    train: TrainConfig = field(default_factory=TrainConfig)


T = TypeVar("T")


def _apply(section: T, values: dict[str, Any], where: str) -> T:
    known = {f.name for f in fields(section)}  # type: ignore[arg-type]
    for key in values:
        if key not in known:
            raise ConfigError(f"{where}: unknown option '{key}' (known: {', '.join(sorted(known))})")
    return _checked(dataclasses.replace(section, **values), where)  # type: ignore[type-var]


def _section_name(section: Any) -> str:
    return next(f.name for f in fields(Config) if f.default_factory is type(section))  # type: ignore[misc]


def _checked(section: T, where: str | None = None, flags: tuple[str, ...] = ()) -> T:
    """The section validated by its model (formats/config_sections.py); a bad value is a one-line ConfigError
    naming the config key (and the flag, when a flag set it)."""
    from loss_slam_cli.formats.config_sections import SectionError, check_section

    name = _section_name(section)
    try:
        return check_section(name, section)
    except SectionError as exc:
        key = str(exc).split(":")[0].split("[")[0]
        flag = _flag(key) if key in flags else None
        place = where or (f"{flag} ([{name}] {key})" if flag else f"[{name}]")
        message = str(exc) if where or not flag else str(exc)[len(key) + 2:]
        raise ConfigError(f"{place}: {message}") from None


def _flag(key: str) -> str:
    """The command-line spelling of the option that sets `key` in the running command, if there is one."""
    try:  # typer >= 0.20 carries its own click
        from typer._click.globals import get_current_context
    except ImportError:
        from click import get_current_context

    ctx = get_current_context(silent=True)
    for param in ctx.command.params if ctx is not None else []:
        if param.name == key and getattr(param, "opts", None):
            return max(param.opts, key=len)
    return "--" + key.replace("_", "-")


def load_config(path: str | Path | None) -> Config:
    """Defaults, updated from a TOML file if given."""
    cfg = Config()
    if path is None:
        return cfg
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    sections = {f.name for f in fields(Config)}
    for name, values in data.items():
        if name not in sections or not isinstance(values, dict):
            raise ConfigError(f"{path}: unknown section [{name}] (known: {', '.join(sorted(sections))})")
        setattr(cfg, name, _apply(getattr(cfg, name), values, f"{path} [{name}]"))
    return cfg


def override(section: T, **flags: Any) -> T:
    """Apply command-line flags that were given (not None) on top of a section."""
    given = {k: v for k, v in flags.items() if v is not None}
    if not given:
        return section
    return _checked(dataclasses.replace(section, **given), flags=tuple(given))  # type: ignore[type-var]


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def to_toml(cfg: Config) -> str:
    out = []
    for sec in fields(Config):
        out.append(f"[{sec.name}]")
        section = getattr(cfg, sec.name)
        for f in fields(section):
            out.append(f"{f.name} = {_toml_value(getattr(section, f.name))}")
        out.append("")
    return "\n".join(out)
