"""RUN/associations.jsonl: every detection's decision as the back end made it, its published schema, its ids
against landmarks.json and the lifecycle, its mixture weights against the final estimate, and the views that
draw it (the .rrd read back with rerun's reader, map.mcap with mcap's)."""

from __future__ import annotations

import json
from collections import Counter, defaultdict
from pathlib import Path

import gtsam
import jsonschema
import numpy as np
import pytest

from loss_slam_cli.config import SimConfig
from loss_slam_cli.sim.generate import generate
from loss_slam_cli.slam.da_quality import association_quality
from loss_slam_cli.slam.factors import bearing_range_factor
from bad_input_helpers import run_cli
from slam_helpers import corridor, noisy_odometry, obj, params, restyle, run, view_latents

SCHEMA = Path(__file__).resolve().parents[1] / "docs" / "schemas" / "associations.schema.json"
MAX_DEPTH = 4.0  # m: the sim sees to 6 m, so some oracle detections are beyond it


@pytest.fixture(scope="module")
def ambiguous(tmp_path_factory):
    """EM on a crowded sim world (seed 5, 20 objects) with loose gates, so that some detections get a mixture,
    and a max depth under the sim's range, so that some are rejected."""
    from loss_slam_cli.cli import main

    root = tmp_path_factory.mktemp("associations")
    generate(root / "world", SimConfig(seed=5, frames=24, width=160, height=120, objects=20))
    run_dir = root / "run"
    with pytest.raises(SystemExit) as done:
        main(["slam", str(root / "world"), "--detections", "oracle", "--odometry", "noisy-gt:2", "--backend", "em",
              "--alpha", "0", "--pixel-sigma", "20", "--range-sigma", "0.15", "--max-depth", str(MAX_DEPTH),
              "--run", str(run_dir), "--no-progress"])
    assert done.value.code in (0, None)
    return root / "world", run_dir


def read_lines(run_dir: Path) -> tuple[dict, list[dict]]:
    lines = [json.loads(line) for line in (run_dir / "associations.jsonl").read_text().splitlines()]
    return lines[0], lines[1:]


def map_of(run_dir: Path) -> dict[int, dict]:
    return {lm["id"]: lm for lm in json.loads((run_dir / "landmarks.json").read_text())["landmarks"]}


def test_every_line_validates_and_names_the_map_or_says_why_not(ambiguous):
    world, run_dir = ambiguous
    validator = jsonschema.Draft202012Validator(json.loads(SCHEMA.read_text()))
    header, lines = read_lines(run_dir)
    for line in [header, *lines]:
        assert [e.message for e in validator.iter_errors(line)] == []
    assert header["units"]["timestamp"] == "s" and "landmarks.json" in header["coordinate_frames"]["landmark"]
    # one line per object of the detections file, in its order
    frames = [json.loads(f) for f in (world / "detections_oracle.jsonl").read_text().splitlines()[1:]]
    expected = [(f["frame_index"], i, o.get("gt_object_id")) for f in frames for i, o in enumerate(f["objects"])]
    got = [(a["frame_index"], a["detection"], a["gt_object_id"]) for a in lines if a["decision"] != "rejected"]
    rejected = [a for a in lines if a["decision"] == "rejected"]
    assert [(a["frame_index"], a["detection"]) for a in lines] == [(f, i) for f, i, _ in expected]
    assert set(got) <= set(expected)  # the back end's indices map back to the file's: the same objects
    ranges = {(f["frame_index"], i): o["range"] for f in frames for i, o in enumerate(f["objects"])}
    assert rejected and all(a["rejected_by"] == "max_depth" and ranges[a["frame_index"], a["detection"]] > MAX_DEPTH for a in rejected)
    assert all(ranges[a["frame_index"], a["detection"]] <= MAX_DEPTH for a in lines if a["decision"] != "rejected")
    landmarks = map_of(run_dir)
    for a in lines:
        if a["decision"] == "rejected":
            assert a["landmark"] is None
            continue
        named = [(a["landmark"], a["landmark_status"])] + [(c["landmark"], c["landmark_status"]) for c in a["candidates"] + a["components"]]
        for j, status in named:  # an id is on the map, or its status says why not
            assert (j in landmarks) == (status == "confirmed"), (a, j)
        assert a["on_map"] == (a["landmark"] in landmarks)
    statuses = Counter(a["landmark_status"] for a in lines if not a["on_map"] and a["decision"] != "rejected")
    assert statuses and set(statuses) <= {"tentative", "discarded"}


def test_on_oracle_detections_the_associations_are_the_ground_truth_objects(ambiguous):
    _, run_dir = ambiguous
    _, lines = read_lines(run_dir)
    report = json.loads((run_dir / "report.json").read_text())
    landmarks = map_of(run_dir)
    kept = [a for a in lines if a["decision"] != "rejected"]
    on_map = [a for a in kept if a["on_map"]]
    quality = association_quality((a["landmark"], a["gt_object_id"]) for a in on_map)
    assert quality["precision"] == report["da_quality"]["precision"]
    assert quality["recall"] == report["da_quality"]["recall"]
    assert len(kept) - len(on_map) == report["da_quality"]["detections_off_map"]
    # precision = the share of detections whose landmark stands for their own object (landmarks.json's gt_object_id)
    own = sum(a["gt_object_id"] == landmarks[a["landmark"]]["gt_object_id"] for a in on_map)
    assert own / len(on_map) == pytest.approx(quality["precision"]) and quality["precision"] > 0.9
    # and the map counts the same detections
    assert Counter(a["landmark"] for a in on_map) == {j: lm["observations"] for j, lm in landmarks.items()}
    assert sum(a["decision"] == "new_landmark" for a in kept) == report["lifecycle"]["created"]
    assert report["associations"]["mixture"] == sum(a["factor"] == "em" for a in kept) > 0


def test_mixture_lines_list_their_weights(ambiguous):
    _, run_dir = ambiguous
    _, lines = read_lines(run_dir)
    mixtures = [a for a in lines if a.get("components")]
    assert mixtures
    for a in mixtures:
        weights = [c["weight"] for c in a["components"]]
        assert sum(weights) == pytest.approx(1.0, abs=1e-5) and sum(c["prior_weight"] for c in a["components"]) == pytest.approx(1.0, abs=1e-5)
        assert a["winner"] == a["components"][int(np.argmax(weights))]["landmark"] == a["landmark"]
        accepted = [c for c in a["candidates"] if c["outcome"] == "accepted"]
        assert len(accepted) >= 2 and sum(c["gate_weight"] for c in accepted) == pytest.approx(1.0, abs=1e-5)


def _recorded_components(lines: list[dict], landmarks: dict) -> set[tuple[int, int, int, float]]:
    return {(a["keyframe"], a["detection"], c["landmark"], round(c["weight"], 3))
            for a in lines if a["on_map"] and len(a.get("components", [])) > 1
            for c in a["components"] if c["landmark"] in landmarks}


def test_rerun_logs_a_line_per_mixture_component_with_its_weight(ambiguous, tmp_path, capsys):
    import rerun.chunk as chunk

    _, run_dir = ambiguous
    code, _, err = run_cli(capsys, "view", run_dir, "--rrd", tmp_path / "run.rrd", "--no-images")
    assert code == 0, err
    assert "no associations.jsonl" not in err
    rows = defaultdict(list)
    for c in chunk.RrdReader(tmp_path / "run.rrd").stream().to_chunks():
        rows[c.entity_path] += c.to_record_batch().to_pylist()
    logged = set()
    for r in rows["/world/associations/mixtures"]:
        strips, labels, weights = r.get("LineStrips3D:strips") or [], r.get("LineStrips3D:labels") or [], r.get("weight") or []
        assert len(strips) == len(labels) == len(weights) == len(r.get("landmark") or [])
        for d, j, w, label in zip(r.get("detection") or [], r.get("landmark") or [], weights, labels):
            assert label == f"det {d} L{j} w={w:.3f}"
            logged.add((r["keyframe"], d, j, round(w, 3)))
    _, lines = read_lines(run_dir)
    landmarks = map_of(run_dir)
    assert logged and logged == _recorded_components(lines, landmarks)
    # the plain association lines: one per detection on the map, to the landmark associations.jsonl names
    labels = Counter(label for r in rows["/world/associations"] for label in (r.get("LineStrips3D:labels") or []))
    assert sum(labels.values()) == sum(a["on_map"] for a in lines)
    for a in lines:
        if a["on_map"]:
            assert any(label.startswith(f"det {a['detection']} -> L{a['landmark']}") for label in labels)


def test_map_mcap_holds_the_mixture_components_and_weights(ambiguous, capsys):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    _, run_dir = ambiguous
    code, _, err = run_cli(capsys, "view", run_dir, "--mcap", "--no-images")
    assert code == 0, err
    logged = set()
    with open(run_dir / "map.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for k, (_, _, _, update) in enumerate(reader.iter_decoded_messages(topics=["/landmarks"])):
            [mixtures] = [e for e in update.entities if e.id == "mixtures"]
            assert len(mixtures.lines) == len(mixtures.metadata) == len(mixtures.texts)
            for kv, line in zip(mixtures.metadata, mixtures.lines):
                det, landmark = kv.key.removeprefix("det ").split(" -> L")
                logged.add((k, int(det), int(landmark), round(float(kv.value), 3)))
                assert len(line.points) == 2
    _, lines = read_lines(run_dir)
    assert logged and logged == _recorded_components(lines, map_of(run_dir))


def twins():
    """Two same-looking objects 25 cm apart and a large assumed pixel noise: ambiguous detections (test_slam_loop)."""
    A, B = obj(1, 1, 1.0, 2.5, 0.15), obj(2, 1, 1.25, 2.5, 0.15)
    gt, dets = corridor([A, B], 60, step=0.07)
    return dets, noisy_odometry(gt, 2, seed=0)


@pytest.mark.parametrize("backend", ["em", "mm"])
def test_mixture_weights_are_the_component_posteriors_at_the_final_estimate(backend):
    dets, odometry = twins()
    result = run(dets, odometry, backend, pixel_sigma=10.0)
    noise = params(backend, pixel_sigma=10.0).noise
    positions = {lm.id: lm.position for lm in result.landmarks}
    poses = result.trajectory.poses()
    checked = 0
    for r in result.associations:
        if len(r.components) < 2 or any(c.landmark not in positions for c in r.components):
            continue
        det = dets[r.frame_index].objects[r.detection]  # every frame is a keyframe, nothing beyond max depth
        costs = []
        for c in r.components:
            values = gtsam.Values()
            values.insert(gtsam.symbol("x", 0), gtsam.Pose3(poses[r.keyframe]))
            values.insert(gtsam.symbol("l", 0), positions[c.landmark])
            e = bearing_range_factor(gtsam.symbol("x", 0), gtsam.symbol("l", 0), det.bearing, det.range, noise).whitenedError(values)
            costs.append(0.5 * float(e @ e) - np.log(c.prior_weight))
        posterior = np.exp(-(np.array(costs) - min(costs)))
        posterior /= posterior.sum()
        assert [c.weight for c in r.components] == pytest.approx(posterior, abs=1e-9)
        assert r.winner == r.components[int(np.argmin(costs))].landmark == r.landmark
        assert r.factor == {"em": "em", "mm": "max_mixture"}[backend]
        checked += 1
    assert checked > 0


def test_detections_of_a_merged_landmark_name_its_survivor():
    u, w, m = view_latents(0.7)  # test_slam_merge's viewpoint world: one object seen as two, merged later
    gt, dets = corridor([obj(1, 1, 1.0, 2.5)], 60, step=0.05)
    result = run(restyle(dets, lambda k, d: u if k < 20 else (w if k < 40 else m)), noisy_odometry(gt, 2, seed=0), "em")
    [merge] = result.merges
    kept, gone = merge["kept"], merge["merged"]
    assert {r.landmark for r in result.associations} == {kept} and {r.status for r in result.associations} == {"confirmed"}
    assert {r.decided_landmark for r in result.associations} == {kept, gone}  # as decided, before the merge
    assert all(c.landmark == kept for r in result.associations for c in r.candidates)
    assert any(c.decided_landmark == gone for r in result.associations for c in r.candidates)


def test_a_run_folder_without_associations_is_reconstructed_with_a_notice(ambiguous, tmp_path, capsys):
    import shutil

    _, run_dir = ambiguous
    old = tmp_path / "old"
    shutil.copytree(run_dir, old)
    (old / "associations.jsonl").unlink()
    code, _, err = run_cli(capsys, "view", old, "--rrd", tmp_path / "old.rrd", "--no-images")
    assert code == 0, err
    assert "no associations.jsonl" in err
    from loss_slam_cli.views.run_folder import RunFolder
    from loss_slam_cli.views.scene import RECONSTRUCTED, build_scene

    scene = build_scene(RunFolder(old), images=False)
    assert scene.associations == RECONSTRUCTED and any(d.landmark is not None for kf in scene.keyframes for d in kf.detections)
    assert not any(d.components for kf in scene.keyframes for d in kf.detections)


def test_a_malformed_associations_file_is_one_line_naming_it(ambiguous, tmp_path, capsys):
    import shutil

    _, run_dir = ambiguous
    broken = tmp_path / "broken"
    shutil.copytree(run_dir, broken)
    lines = (broken / "associations.jsonl").read_text().splitlines()
    lines[2] = lines[2].replace('"decision":"', '"decision":"maybe_')
    (broken / "associations.jsonl").write_text("\n".join(lines) + "\n")
    code, _, err = run_cli(capsys, "view", broken, "--mcap", "--no-images")
    assert code == 1 and len(err.strip().splitlines()) == 1
    assert "associations.jsonl" in err and "line 3" in err and "decision" in err
    assert not (broken / ".map.mcap.partial").exists()
