"""The broad depth corpus: never a held-out kind, never an evaluation world; seeded; and a
CI-sized training run on it that exports a working ONNX stand-in."""

import re
from pathlib import Path

import numpy as np
import pybullet as p
import pytest

from codrone.training import depth_corpus
from codrone.training.depth_corpus import (
    CORPUS_SEEDS,
    EVALUATION_SEED_CEILING,
    SHAPES,
    VARIETIES,
    CorpusConfig,
    corpus_world,
    random_colour,
    random_shape,
    record_corpus_world,
)
from sitl_bridge.camera import PALETTE
from sitl_bridge.obstacles import NOVEL_KINDS

REPO = Path(__file__).resolve().parent.parent
SMALL = CorpusConfig(frames_per_world=3, world_length_m=120.0)


def _forbidden(*_args, **_kwargs):
    raise AssertionError("the depth corpus called a held-out kind's generator")


def test_corpus_never_calls_the_novel_kinds_generators(monkeypatch):
    from sitl_bridge import scene, world_mixes

    for name in ("mix_on_road", "_novel_at", "_crossing_at", "_along_at", "_partition_at"):
        monkeypatch.setattr(world_mixes, name, _forbidden)
    drawn = scene._novel_parts

    def novel_parts(o, index):  # asked of every non-seen kind; must never draw one
        parts = drawn(o, index)
        if parts is not None:
            _forbidden()
        return parts

    monkeypatch.setattr(scene, "_novel_parts", novel_parts)
    for seed in CORPUS_SEEDS[:3]:  # one world of each level
        world = corpus_world(seed, SMALL)
        assert not {o.kind for o in world.obstacles} & set(NOVEL_KINDS)
        assert all(o.motion is None for o in world.obstacles)
    data = record_corpus_world(CORPUS_SEEDS[0], SMALL)
    assert data["rgb"].shape == (3, 96, 96, 3) and data["rgb"].dtype == np.uint8
    assert data["depth"].shape == (3, 48, 48) and float(data["depth"].min()) > 0.0
    dense3 = CorpusConfig.broad3(frames_per_world=3, world_length_m=120)
    assert record_corpus_world(CORPUS_SEEDS[1], dense3)["rgb"].shape == (3, 96, 96, 3)
    dense4 = CorpusConfig.broad4(frames_per_world=4, world_length_m=120)
    assert record_corpus_world(CORPUS_SEEDS[2], dense4)["rgb"].shape == (4, 96, 96, 3)
    dense5 = CorpusConfig.broad5(frames_per_world=4, world_length_m=120)
    assert record_corpus_world(CORPUS_SEEDS[3], dense5)["rgb"].shape == (4, 96, 96, 3)


def _documented_seeds() -> set[int]:
    seeds: set[int] = set()
    for path in [*REPO.glob("docs/**/*.md"), REPO / "README.md"]:
        for a, b in re.findall(r"seeds? (\d{2,6})(?:[-–](\d{2,6}))?", path.read_text()):
            seeds.update(range(int(a), int(b or a) + 1))
    for path in REPO.glob("docs/results/**/*.json"):
        seeds.update(int(v) for v in re.findall(r'"seed": (\d+)', path.read_text()))
    return seeds


def test_corpus_worlds_are_never_evaluation_worlds():
    from codrone.bench.depth import DEFAULT_SEEDS
    from codrone.seeds import parse_seeds
    from codrone.training.depth_dataset import TEST_SEEDS, TRAIN_SEEDS

    flown = _documented_seeds() | set(parse_seeds(DEFAULT_SEEDS)) | set(range(1000, 1010))
    flown |= set(TEST_SEEDS) | set(TRAIN_SEEDS)
    assert len(flown) > 50 and max(flown) < EVALUATION_SEED_CEILING
    assert min(CORPUS_SEEDS) >= EVALUATION_SEED_CEILING
    assert not set(CORPUS_SEEDS) & flown
    with pytest.raises(ValueError, match="corpus seeds"):
        corpus_world(2000, SMALL)


def test_corpus_is_seeded():
    a = record_corpus_world(CORPUS_SEEDS[1], SMALL)
    b = record_corpus_world(CORPUS_SEEDS[1], SMALL)
    assert np.array_equal(a["rgb"], b["rgb"]) and np.array_equal(a["depth"], b["depth"])


def test_shapes_and_colours_are_broad():
    rng = np.random.default_rng(0)
    drawn = [random_shape(rng, 0.0, 0.0) for _ in range(400)]
    # Thin bars and wires: radius under 6 cm, some tilted far from the horizontal.
    bars = [q for s in drawn for q in s if q[0] == "cylinder" and q[1][0] <= 0.06]
    assert len(bars) > 40
    assert len(SHAPES) == 6 and max(len(s) for s in drawn) >= 5  # clutter and bands
    asphalt = np.array(PALETTE["asphalt"]) / 255.0
    colours = np.array([random_colour(rng)[:3] for _ in range(1000)])
    near_road = np.abs(colours - asphalt).max(axis=1) < 0.1
    assert 0.05 < near_road.mean() < 0.4
    assert np.ptp(colours, axis=0).min() > 0.9  # every channel spans its range


def test_ci_sized_broad_training_run_exports_a_matching_onnx_standin(tmp_path):
    import json

    from codrone.training.train_depth import main
    from edge.depth.base import check_depth_backend
    from edge.depth.registry import make_backend
    from edge.depth.standin import export_standin_onnx, load_standin

    out = tmp_path / "broad.pt"
    argv = ["--corpus", "broad", "--corpus-worlds", "1", "--frames-per-world", "6",
            "--epochs", "1", "--test-worlds", "1", "--test-frames-per-world", "3",
            "--threads", "1", "--out", str(out), "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    metrics = json.loads(out.with_name("broad_metrics.json").read_text())
    assert metrics["corpus"] == "broad" and metrics["train_frames"] == 6
    assert min(metrics["train_seeds"]) >= EVALUATION_SEED_CEILING
    model, _ = load_standin(out)
    onnx_path = export_standin_onnx(model, tmp_path / "broad.onnx")
    torch_b, onnx_b = make_backend(f"standin:{out}"), make_backend(f"standin:{onnx_path}")
    check_depth_backend(onnx_b)
    frame = np.random.default_rng(1).integers(0, 255, (200, 200, 3), dtype=np.uint8)
    a, b = torch_b.estimate([frame])[0].values, onnx_b.estimate([frame])[0].values
    assert np.allclose(a, b, rtol=1e-3)


def test_onnx_standin_errors_name_the_file(tmp_path):
    from edge.depth.base import DepthBackendError
    from edge.depth.standin_onnx import StandinOnnxBackend

    with pytest.raises(DepthBackendError, match="not found"):
        StandinOnnxBackend(tmp_path / "none.onnx")
    (tmp_path / "bad.onnx").write_bytes(b"junk")
    with pytest.raises(DepthBackendError, match="bad.onnx"):
        StandinOnnxBackend(tmp_path / "bad.onnx")


def test_module_only_builds_levels():
    # The corpus's worlds come from the levels' generator alone (no mix is ever asked for).
    src = Path(depth_corpus.__file__).read_text()
    assert "world_mixes" not in src.split('"""', 2)[2]
    assert "MIXES" not in src


def test_eval_flights_can_fly_navnet_depth_on_the_broad_onnx_standin():
    from codrone.sim.policies import make_sim_policy

    spec = "standin:edge/weights/standin_depth_broad.onnx"
    policy = make_sim_policy("navnet+depth", "onnx", depth_model=spec)
    assert policy.name == "navnet+depth"
    assert "standin_depth_broad.onnx" in policy.depth.description
    default = make_sim_policy("navnet+depth")
    assert "standin_depth.pt" in default.depth.description


def test_off_ground_marks_obstacles_never_the_flat_ground():
    import torch

    from codrone.training.train_depth import off_ground

    h = w = 80
    dy = np.arange(h) + 0.5 - h / 2.0
    for alt in (1.6, 2.0, 2.4):  # the corpus's altitudes: flat ground is never marked
        ground = np.where(dy > 0, alt * (w / 2.0) / np.maximum(dy, 1e-3), 100.0)
        depth = torch.from_numpy(np.repeat(ground[:, None], w, 1)[None].astype(np.float32))
        assert not off_ground(depth).any()
        depth[0, 30:45, 10:14] = 6.0  # a post 6 m ahead, across the horizon
        mask = off_ground(depth)[0]
        assert mask[30:41, 10:14].all() and mask.sum() <= 15 * 4


def test_corpus_variety_2_is_denser_and_raises_boxes():
    with pytest.raises(ValueError, match="variety"):
        CorpusConfig(variety=max(VARIETIES) + 1)
    dense = CorpusConfig.dense()
    assert dense.variety == 2 and dense.min_shapes == 3 and dense.max_shapes == 12

    def raised(variety: int) -> int:  # box-only shapes whose largest box is off the ground
        rng = np.random.default_rng(3)
        drawn = [random_shape(rng, 0.0, 0.0, variety) for _ in range(600)]
        bodies = [max(s, key=lambda q: np.prod(q[1])) for s in drawn
                  if all(q[0] == "box" for q in s)]  # fmt: skip
        return sum(q[2][2] - q[1][2] / 2.0 > 0.25 for q in bodies)

    assert raised(2) > 1.5 * raised(1)  # variety 1 lifts panels only; 2 boxes too
    rng = np.random.default_rng(3)
    drawn = [random_shape(rng, 0.0, 0.0, 2) for _ in range(600)]
    posts = [q for s in drawn for q in s if q[0] == "cylinder" and q[1][0] < 0.03]
    assert posts  # thinner than variety 1's 3 cm floor for posts


def test_ci_sized_broad2_run_at_another_input_size_exports_a_matching_onnx(tmp_path):
    from codrone.training.train_depth import main
    from edge.depth.base import check_depth_backend
    from edge.depth.registry import make_backend
    from edge.depth.standin import export_standin_onnx, load_standin

    out = tmp_path / "b2.pt"
    argv = ["--corpus", "broad2", "--corpus-worlds", "1", "--frames-per-world", "4",
            "--epochs", "1", "--test-worlds", "1", "--test-frames-per-world", "2",
            "--input-size", "64", "--widths", "8,8,8,8,8", "--obstacle-weight", "4",
            "--threads", "1", "--out", str(out), "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    model, meta = load_standin(out)
    assert model.input_size == 64 and model.widths == (8, 8, 8, 8, 8)
    assert meta["corpus"] == "broad2" and meta["obstacle_weight"] == 4.0
    onnx_b = make_backend(f"standin:{export_standin_onnx(model, tmp_path / 'b2.onnx')}")
    check_depth_backend(onnx_b)
    frame = np.random.default_rng(2).integers(0, 255, (200, 200, 3), dtype=np.uint8)
    a = make_backend(f"standin:{out}").estimate([frame])[0].values
    assert np.allclose(a, onnx_b.estimate([frame])[0].values, rtol=1e-3)
    with pytest.raises(SystemExit, match="multiple"):
        main([*argv[:-3], "--input-size", "60", "--out", str(out)])
    # broad3: fine-tuned from those weights, with the near and edge terms.
    out3 = tmp_path / "b3.pt"
    argv3 = ["--corpus", "broad3", "--corpus-offset", "200", "--corpus-worlds", "1",
             "--frames-per-world", "2", "--epochs", "1", "--test-worlds", "1",
             "--test-frames-per-world", "2", "--init", str(out), "--near-weight", "2",
             "--grad-weight", "0.5", "--lr", "1e-3", "--threads", "1", "--out", str(out3),
             "--no-progress"]  # fmt: skip
    assert main(argv3) == 0
    model3, meta3 = load_standin(out3)
    assert model3.input_size == 64 and meta3["init"] == str(out)
    assert meta3["corpus"] == "broad3" and meta3["train_seeds"] == [CORPUS_SEEDS[200]]
    assert meta3["grad_weight"] == 0.5 and meta3["near_weight"] == 2.0
    # broad4: the same recipe on variety 4's worlds.
    out4 = tmp_path / "b4.pt"
    argv4 = [argv3[0], "broad4", argv3[2], "360", *argv3[4:-2], str(out4), "--no-progress"]
    assert main(argv4) == 0
    _, meta4 = load_standin(out4)
    assert meta4["corpus"] == "broad4" and meta4["train_seeds"] == [CORPUS_SEEDS[360]]
    # broad5: variety 5's worlds, beside broad4's (the --also of the union runs).
    out5 = tmp_path / "b5.pt"
    argv5 = [argv3[0], "broad5", argv3[2], "520", *argv3[4:-2], str(out5), "--also",
             "broad4:360:1", "--no-progress"]  # fmt: skip
    assert main(argv5) == 0
    _, meta5 = load_standin(out5)
    assert meta5["corpus"] == "broad5" and meta5["train_seeds"] == [CORPUS_SEEDS[520]]
    assert meta5["also"] == [{"corpus": "broad4", "train_seeds": [CORPUS_SEEDS[360]]}]


def test_corpus_variety_3_adds_contrast_stripes_bent_thin_shapes_and_lattices():
    from codrone.training.corpus_shapes import SHAPES_3, _luma, bent, contrast_pair, striped

    assert SHAPES_3 == ("striped", "bent", "lattice")
    rng = np.random.default_rng(5)
    for _ in range(200):  # one dark and one light colour, whatever the first draw
        a, b = contrast_pair(rng, random_colour)
        assert abs(_luma(a) - _luma(b)) >= 0.45
    stripes = [striped(rng, 0.0, 0.0, random_colour) for _ in range(100)]
    assert min(len({q[4] for q in s}) for s in stripes) >= 2  # two colours, always
    assert max(len(s) for s in stripes) >= 8  # many stripes or cells
    bends = [bent(rng, 0.0, 0.0, random_colour) for _ in range(100)]
    segs = [[q for q in s if q[0] == "cylinder"] for s in bends]
    assert all(max(q[1][0] for q in s) <= 0.12 for s in segs)  # thin
    assert all(q[2][2] >= 0.0 for s in bends for q in s)  # never below the ground
    turned = 0  # consecutive segments that are not parallel: bent, not a straight bar
    for s in segs:
        axes = [np.array(p.getMatrixFromQuaternion(q[3])).reshape(3, 3)[:, 2] for q in s]
        turned += any(abs(float(np.dot(u, v))) < 0.95 for u, v in zip(axes, axes[1:], strict=False))
    assert turned > 60
    drawn = [random_shape(rng, 0.0, 0.0, 3) for _ in range(300)]
    assert len(drawn) == 300 and all(drawn)


def test_corpus_variety_4_adds_upright_figures_and_backdrops():
    from codrone.training.corpus_backdrops import (
        BACKDROP_SHARE,
        WALL_SHARE,
        backdrop_layout,
        figure,
    )

    rng = np.random.default_rng(7)
    figures = [figure(rng, 0.0, 0.0, random_colour) for _ in range(200)]
    tops = []
    for prims in figures:
        assert all(q[2][2] > 0.0 for q in prims)  # standing on the ground, not in it
        assert len({q[4] for q in prims}) >= 2  # parts in their own colours
        tops.append(max(q[2][2] + (q[1][0] if q[0] == "sphere" else q[1][-1] / 2.0)
                        for q in prims))  # fmt: skip
    assert min(tops) > 0.4 and max(tops) < 2.8 and np.ptp(tops) > 1.0  # many statures
    # Layouts: the shares as set; the verge ones on the cliff's side, the camera turned
    # toward it; a wall's shapes always stand before the wall.
    kinds = {"usual": 0, "wall": 0, "verge": 0}
    for i in range(2000):
        sign = 1.0 if i % 2 else -1.0
        lay = backdrop_layout(rng, 0.0, 0.0, 0.0, 3.5, sign, 5.0, (0.8, 25.0), random_colour)
        if lay.backdrop:
            kinds["wall"] += 1
            wall_x = float(np.mean([q[2][0] for q in lay.backdrop]))  # the bands' centre
            assert lay.ahead_m[1] <= wall_x - 1.5 + 1e-9 and lay.across is None
        elif lay.across is not None:
            kinds["verge"] += 1
            lo, hi = lay.across
            assert 3.5 < sign * lo <= 8.5 and 3.5 < sign * hi <= 8.5
            assert lay.turn_rad * sign < 0.0  # right (sign +1) is a smaller heading
        else:
            kinds["usual"] += 1
    assert abs(kinds["wall"] / 2000 - BACKDROP_SHARE * WALL_SHARE) < 0.04
    assert abs(kinds["verge"] / 2000 - BACKDROP_SHARE * (1 - WALL_SHARE)) < 0.04
    drawn = [random_shape(rng, 0.0, 0.0, 4) for _ in range(300)]
    assert sum(len({q[4] for q in s}) >= 3 and len(s) >= 4 for s in drawn) > 20


def test_also_adds_another_corpus_s_worlds_after_the_first_and_names_them(tmp_path):
    from codrone.training.train_depth import main, parse_also
    from edge.depth.standin import load_standin

    out = tmp_path / "u.pt"
    cache = tmp_path / "u.npz"
    argv = ["--corpus", "broad2", "--corpus-worlds", "1", "--also", "broad3:200:1",
            "--frames-per-world", "2", "--epochs", "1", "--test-worlds", "1",
            "--test-frames-per-world", "1", "--input-size", "64", "--widths", "8,8,8,8,8",
            "--threads", "1", "--cache", str(cache), "--out", str(out),
            "--no-progress"]  # fmt: skip
    assert main(argv) == 0
    with np.load(cache) as z:
        assert z["rgb"].shape[0] == 4  # two worlds' two frames, broad2's first
    _, meta = load_standin(out)
    assert meta["corpus"] == "broad2" and meta["train_seeds"] == [CORPUS_SEEDS[0]]
    assert meta["also"] == [{"corpus": "broad3", "train_seeds": [CORPUS_SEEDS[200]]}]
    for bad, why in (("broad3:200", "NAME:OFFSET:WORLDS"), ("novel:0:1", "unknown corpus"),
                     ("broad3:999:5", "not in the corpus")):  # fmt: skip
        with pytest.raises(SystemExit, match=why):
            parse_also(bad)


def _lowest_z(prim) -> float:
    """The lowest point of a primitive (boxes and cylinders by their rotated corners)."""
    shape, dims, centre, quat = prim[0], prim[1], np.array(prim[2]), prim[3]
    if shape == "sphere":
        return float(centre[2] - dims[0])
    rot = np.array(p.getMatrixFromQuaternion(quat)).reshape(3, 3)
    half = np.array(dims) / 2.0 if shape == "box" else np.array([dims[0], dims[0], dims[1] / 2])
    corners = np.array(np.meshgrid(*[[-h, h] for h in half])).reshape(3, -1).T
    return float((centre + corners @ rot.T)[:, 2].min())


def test_corpus_variety_5_holds_things_up_at_flight_height_over_open_ground():
    from codrone.training.corpus_overhead import DRAW_5, LOW_EDGE_M, SHAPES_5

    assert SHAPES_5 == ("sign", "gantry", "bough", "hanging") and set(DRAW_5) == set(SHAPES_5)
    rng = np.random.default_rng(11)
    for name, draw in DRAW_5.items():
        lows, under = [], 0
        for _ in range(150):
            prims = draw(rng, 0.0, 0.0, random_colour)
            assert prims and all(q[0] in ("box", "cylinder", "sphere") for q in prims)
            # What stands on the ground is thin (posts, a trunk, cords); the rest is held up.
            held = [q for q in prims if _lowest_z(q) > 0.05]
            grounded = [q for q in prims if _lowest_z(q) <= 0.05]
            assert held, name
            assert all(min(q[1][:2]) <= 0.5 for q in grounded if q[0] == "box"), name
            lows.append(min(_lowest_z(q) for q in held))
            under += bool(grounded)
        lows_a = np.array(lows)
        assert lows_a.min() > 0.3 and np.median(lows_a) > 1.2, name  # around flight height
        assert lows_a.max() <= LOW_EDGE_M[1] + 0.1, name
        if name in ("sign", "gantry", "bough"):
            assert under > 0, name  # some stand on posts or a trunk
    drawn = [random_shape(rng, 0.0, 0.0, 5) for _ in range(400)]
    assert all(drawn)
