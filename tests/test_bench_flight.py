"""codrone bench flight: its before / after sides fly the same flight, the grid count, and
the families bench."""

from codrone.bench.families import bench_families, format_families
from codrone.bench.flight import bench_fly, grid_size, reference_parts
from navcore.navnet import NavNet
from sitl_bridge.camera import ForwardCamera


def test_reference_parts_swap_the_code_in_and_back():
    forward, composite = NavNet.forward, ForwardCamera._composite_ground
    with reference_parts():
        assert NavNet.forward is not forward
        assert ForwardCamera._composite_ground is not composite
    assert NavNet.forward is forward and ForwardCamera._composite_ground is composite


def test_before_and_after_fly_the_same_flight():
    out = bench_fly(1000, "medium", 2.0, seconds=2.0, rounds=1, policy="navnet")
    assert out["identical"] and out["duration_s"] > 1.9
    assert out["cpu_before"] > 0.0 and out["cpu_after"] > 0.0


def test_grid_size_counts_every_method_of_the_paper_config():
    g = grid_size()
    # 8 linked methods x 4 traces + 4 others, x 2 worlds x 6 speeds x 5 seeds, + the case study
    assert g["flights"] == (8 * 4 + 4) * 2 * 6 * 5 + 1
    assert g["sim_s"] == (g["flights"] - 1) * 300.0 + 300.0


def test_the_families_bench_flies_each_family_both_ways_and_compares_the_records():
    out = bench_families(seconds=3.0, families=(("codrone-paper", "codrone-paper-novlm"),),
                         worlds=("medium",), cases=((101, 1.5),))  # fmt: skip
    (row,) = out["rows"]
    assert row["identical"] and row["ends"] == ["time_limit", "time_limit"]
    assert row["alone_s"] > 0.0 and 0.0 < row["prefix_s"] <= row["family_s"]
    assert "1 families of <= 3 s" in format_families(out)


def test_parallel_bench_flies_both_sides_and_compares_their_records():
    from codrone.bench.parallel import bench_parallel, format_parallel

    r = bench_parallel(seconds=1.0, rounds=1, workers=1)
    assert len(r["flights"]) == 8 and r["identical"]
    assert r["wall_before_s"] > 0 and r["wall_after_s"] > 0
    assert "one depth thread" in format_parallel(r)
