"""`deltaftc bench`: its pieces on tiny episodes (the numbers are not timed against targets)."""

import json
import math
import re

from deltaftc import cli
from deltaftc.bench.closed_loop import STAGES, bare_plant, bench_closed_loop, bench_sensor_side, setup
from deltaftc.bench.recording import bench_recording
from deltaftc.bench.suite import assemble, format_table, json_default
from deltaftc.bench.throughput import bench_batch
from deltaftc.bench.timing import machine_info
from deltaftc.resources import SCENARIO_DIR


def test_bench_pieces_table_and_json(tmp_path):
    env = setup(0.05)
    cl = bench_closed_loop(env, 1, lambda s: None)
    r = cl.pop("_result")
    assert r.status == "ok" and r.n == 50
    tm, n = bare_plant(env, r)
    assert n == 50 and tm.cpu >= 0.0 and tm.wall > 0.0
    assert math.isfinite(cl["ratio"]) and cl["ratio"] > 0
    assert set(STAGES) <= set(cl["stage_share"])
    assert abs(sum(cl["stage_share"].values()) - 1.0) < 1e-2
    bat = bench_batch(True, lambda s: None, duration=0.05, batch=3, sizes=(2, 4))
    assert bat["identical_to_one_at_a_time"] is True and bat["batch_size"] == 3
    assert math.isfinite(bat["value"]) and set(bat["campaign_like_ms_per_episode"]) == {"2", "4"}
    na = {"value": None, "reason": "skipped in the test"}
    info = machine_info()
    info["load_avg_after"] = info["load_avg_before"] = None
    rec = bench_recording(env, reps=1)
    assert rec["paper_run"]["controllers"] == ["ftc_hinf", "ftc_smc", "ftc_fl", "hinf", "smc", "fl"]
    assert rec["single_controller"]["controllers"] == ["ftc_hinf"]
    assert rec["value"] > 1.0 and rec["first_write_value"] >= rec["value"] and rec["paper_run"]["rrd_bytes"] > 0
    split = rec["cost_split"]
    assert 0.0 < split["rerun_share"] <= 1.0 and math.isclose(sum(split["shares"].values()), 1.0)
    assert 1.0 < rec["rerun_floor_value"] <= rec["paper_run"]["value"]
    sen = bench_sensor_side(env, 1, lambda s: None)
    assert sen["engine"] == "compiled" and sen["episode"]["periods"] == 50
    assert sen["ratio"] == sen["sensor_faults_us_per_period"] / sen["actuator_only_us_per_period"] > 0
    res = assemble(True, cl, dict(rec, value=1.05), na, {"value": 1.9}, bat, info, sen)
    keys = {
        "closed_loop_over_bare_step",
        "recording_overhead",
        "render_fps",
        "campaign_speedup_2_workers",
        "batch_speedup",
    }
    assert keys <= set(res) and res["main_job_wall_s"] is None  # not measured here
    for k in keys - {"render_fps"}:
        assert math.isfinite(res[k]), k
    assert res["targets"]["recording_overhead"]["pass"] is True
    assert res["targets"]["render_fps"]["pass"] == "n/a"
    assert res["campaign_ms_per_episode"].keys() == {"2", "4"} and res["stage_share"] == cl["stage_share"]
    table = format_table(res)
    for k in keys:
        assert k in table
    assert re.search(r"main_job_wall_s +n/a", table) and "main job: n/a (not measured)" in table
    assert "stage shares" in table and "render: n/a (skipped in the test)" in table
    assert "recording, paper_run (ftc_hinf, ftc_smc, ftc_fl, hinf, smc, fl)" in table
    assert "the floor of recording_overhead" in table
    assert "sensor faults (sensor_faults, compiled)" in table
    doc = json.loads(json.dumps(res, default=json_default))
    assert keys <= set(doc) and doc["details"]["batch"]["batch_size"] == 3


def test_bench_command_is_registered():
    argv = ["bench", "--quick", "--json", "x.json"]
    args = cli.build_parser(argv).parse_args(argv)
    assert args.quick is True and args.json == "x.json" and args._run.__module__ == "deltaftc.cli.bench"


def test_an_unwritable_json_path_is_refused_before_the_bench_runs(tmp_path, monkeypatch, capsys):
    import deltaftc.cli.bench as bench_cli

    def never(**_kw):
        raise AssertionError("the bench ran although its output cannot be written")

    monkeypatch.setattr(bench_cli, "run_bench", never)
    (tmp_path / "afile").write_text("not a folder")
    assert cli.main(["bench", "--quick", "--json", str(tmp_path / "afile" / "b.json")]) == cli.EXIT_BAD_INPUT
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--json" in err[0] and "cannot write there" in err[0]


def test_main_job_phases_and_physics_floor(tmp_path):
    """The main job's pieces: the phase lines a run writes off a terminal are parsed, and the
    physics floor replays a written run's episodes through mujoco.rollout."""
    from deltaftc.bench.main_job import format_main_job, parse_phases, physics_floor
    from deltaftc.engine.progress import Progress

    shown = Progress(quiet=True)
    shown.done("episodes", "2 x 300 periods, 0.04 s CPU", 0.05)
    shown.done("figures", "11 png figures in 2 processes", 1.5)
    phases, cpu = parse_phases("\n".join(["noise", *shown.lines]))
    assert phases == {"episodes": 0.05, "figures": 1.5} and cpu == 0.04
    out = tmp_path / "out"
    toml = tmp_path / "short.toml"
    toml.write_text((SCENARIO_DIR / "paper.toml").read_text().replace("duration = 4.0", "duration = 0.3", 1))
    argv = ["run", str(toml), "--out", str(out), "--no-figures", "--no-recording"]
    assert cli.main([*argv, "--controllers", "ftc_hinf,smc", "--quiet"]) == 0
    floor = physics_floor(out, reps=1)
    assert floor["episodes"] == 2 and floor["periods"] == 600 and floor["cpu_s"] > 0
    m = {"value": 2.0, "controllers": ["a", "b"], "repetitions": 1, "wall_s": 2.0, "wall_s_each": [2.0], "cpu_s": 2.5,
         "phases_s": phases, "episodes_cpu_s": 0.04, "figures_share_of_wall": 0.75, "physics_floor": floor,
         "wall_s_without_figures": 1.5, "figures_cost_of_wall": 0.25,
         "ratio_to_physics_floor": 2.0 / floor["cpu_s"], "closed_loop_over_floor": 0.04 / floor["cpu_s"]}  # fmt: skip
    text = "\n".join(format_main_job(m))
    assert "2.00 s wall" in text and "spans 75 % of the wall" in text and "add 25 % of the wall" in text
    assert "physics floor" in text


def test_campaign_throughput_against_the_physics_floor():
    """The floor's time for the campaign's periods over its fastest 1-worker wall time."""
    from deltaftc.bench.suite import campaign_over_floor

    camp = {"runs": [{"workers": 1, "wall_s": 2.0, "episodes": 4}, {"workers": 1, "wall_s": 1.0, "episodes": 4,
                      "episode_wall_sum_s": 0.06}, {"workers": 2, "wall_s": 0.1, "episodes": 4}],
            "duration_s": 0.5, "dt_control_s": 0.001}  # fmt: skip
    assert math.isclose(campaign_over_floor(camp, {"physics_floor": {"us_per_period": 25.0}}), 25e-6 * 2000 / 1.0)
    assert camp["periods_1_worker"] == 2000
    assert math.isclose(camp["episode_us_per_period_1_worker"], 30.0)  # 0.06 s / 2000 periods
    assert math.isclose(camp["episodes_share_of_wall_1_worker"], 0.06)
    assert (
        campaign_over_floor(camp, None) is None
        and campaign_over_floor({}, {"physics_floor": {"us_per_period": 1}}) is None
    )
