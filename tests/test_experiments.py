"""The paper's experiments end to end at tiny sizes: outputs, tables, plots, the report, the same
results from every entry point and under Ray, and the executors.

One module-scoped run builds tiny artefacts and runs every experiment once (``m4c eval all`` for
the ones that need built checkpoints, then the rest on the same executor); the tests read its
outputs. Ray starts once for the module, with 2 CPUs.
"""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from eval.cli import build_parser
from eval.cli import main as cli_main
from eval.experiments.frame import SCHEMA, config_of, jsonable, run_experiment, strip_timings
from eval.experiments.registry import EXPERIMENTS, experiment
from eval.experiments.trial_pool import LocalTrialPool, RayTrialPool, make_trial_pool
from eval.experiments.trials import PLANNER_LABELS, digest, system_of
from toolkit import ArgumentError, UnknownNameError

# one worker builds the experiments' runs and the Ray instance, once (module-scoped fixtures
# are built in every pytest-xdist worker that runs a test of the module)
pytestmark = pytest.mark.xdist_group("experiments")
SCENES = ("supine", "seated")
OWN_SCENE = Path(__file__).resolve().parents[1] / "urdf" / "scenes" / "seated.toml"
# compare on one scene: its seated OMPL plan of seed 1 executes for 46 s of simulated time (8 s)
SCENES_RUN = {"compare": ("supine",)}
# `m4c eval all` at a tiny size, for the experiments that need its built checkpoints
ALL = [
    "--trials", "1", "--seed", "1", "--positives", "20", "--negatives", "100", "--epochs", "2",
    "--onpolicy-plans", "1", "--onpolicy-features", "joints", "--projection-attempts", "8",
    "--time-limit", "5", "--workers", "1", "--no-progress",
    "--experiments", "analytical_50", "checker", "onpolicy_50",
]  # fmt: skip
# the others, on the checker `all` built (compare on the checkers shipped, its default):
# compare executes every planner (MPPI with a short
# limit: its rows, not its successes); stress only plans; execute_50 without MPPI (compare has it)
OTHERS = {
    "compare": [
        "--trials", "1", "--seed", "1", "--mppi-time-limit", "0.2", "--time-limit", "5",
        "--scenes", *SCENES_RUN["compare"],
    ],
    "stress": [
        "--trials", "1", "--seed", "1", "--candidates", "3", "--planners", "crrtc",
        "learned-filter", "--plan-only", "--time-limit", "5",
    ],
    "execute_50": [
        "--trials", "1", "--seed", "1", "--planners", "crrtc", "--disturbances", "slip",
        "--time-limit", "5",
    ],
}  # fmt: skip
PLANNERS_RUN = {
    "analytical_50": ("crrtc", "crrtc-paper"),
    "compare": (
        "crrtc",
        "learned-filter",
        "mppi",
        "atlas-rrtc",
        "crrtc-paper",
        "learned-filter-paper",
    ),
    "stress": ("crrtc", "learned-filter"),
    "onpolicy_50": ("learned-filter", "learned-filter-paper"),
    "execute_50": ("crrtc",),
}
PLOTS = {
    "analytical_50": ("planning_time", "success", "residual_pos", "residual_rot"),
    "compare": ("planning_time", "success", "residual_pos"),
    "stress": ("planning_time", "success", "residual_pos"),
    "checker": ("roc", "planning_time", "success"),
    "onpolicy_50": ("planning_time", "success", "residual_pos"),
    "execute_50": ("planning_time", "success", "residual_pos"),
}
EXECUTED = {"compare", "onpolicy_50", "execute_50"}
TRIAL_KEYS = {
    "index", "scene", "seed", "planner", "executed", "goal", "ee_displacement_m", "task_success",
    "initial_plan_success", "initial_planning_time_s", "reason", "checker_acceptance_rate",
    "projection_calls", "max_contact_pos_error_m", "ee_move_distance_m",
}  # fmt: skip
EXECUTION_KEYS = {
    "replans", "repairs", "total_planning_time_s", "executed_time_s", "wall_time_s",
    "max_contact_rot_error_rad", "min_clearance_m", "max_rom_overshoot_rad",
    "peak_grasp_force_n", "peak_arm_speed_rad_s", "goal_error_m",
    "joint_limit_violation_fraction", "disturbance", "executed_states_sha256",
}  # fmt: skip


def _square(x: int) -> int:
    return x * x


def _fail_on_3(x: int) -> int:
    if x == 3:
        raise ValueError("three")
    return x


@pytest.fixture(scope="module")
def executor():
    """Two forked workers for every experiment of the module (each builds a scene once)."""
    from eval.experiments.trials import preload

    preload(execute=True, checker=True)  # imported once here, inherited by the workers
    ex = LocalTrialPool(2, progress=False)
    yield ex
    ex.close()


@pytest.fixture(scope="module")
def runs(tmp_path_factory, executor) -> Path:
    """Every experiment once, at 1 trial per row, into one directory."""
    from eval.experiments.suite import run_all

    out = tmp_path_factory.mktemp("experiments")
    run_all(build_parser().parse_args(["eval", "all", "--out", str(out), *ALL]), executor)
    checker = str(out / "artefacts" / "checker.pt")
    for name, argv in OTHERS.items():
        head = ["eval", name, "--out", str(out / name), "--no-progress"]
        if name != "compare":  # compare runs with its default: the checkers shipped
            head += ["--checkpoint", checker]
        args = build_parser().parse_args([*head, *argv])
        run_experiment(experiment(name), args, executor)
    return out


@pytest.fixture(scope="module")
def ray_session():
    """One local Ray instance with 2 CPUs for the module (starting it costs seconds)."""
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def _scenes(name: str) -> tuple[str, ...]:
    """The scenes an experiment ran on in the fixture."""
    return SCENES_RUN.get(name, SCENES)


def _doc(runs: Path, name: str) -> dict:
    return json.loads((runs / name / "results.json").read_text(encoding="utf-8"))


def _tables(text: str) -> list[tuple[list[str], list[list[str]]]]:
    """The Markdown tables of a text: (header, rows)."""
    out, lines = [], text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith("|") and i + 1 < len(lines) and lines[i + 1].startswith("|---"):
            rows = []
            for row in lines[i + 2 :]:
                if not row.startswith("|"):
                    break
                rows.append([c.strip() for c in row.strip("|").split("|")])
            out.append(([c.strip() for c in line.strip("|").split("|")], rows))
    return out


@pytest.mark.parametrize("name", list(EXPERIMENTS))
def test_results_json_holds_every_trial_and_its_provenance(runs, name):
    doc = _doc(runs, name)
    assert doc["schema"] == SCHEMA and doc["experiment"] == name
    prov = doc["provenance"]
    assert prov["command"].startswith(f"m4c eval {name} ")
    rerun = build_parser().parse_args(shlex.split(prov["command"])[1:])  # the command reruns it
    assert jsonable(config_of(rerun)) == doc["config"]
    assert set(prov["versions"]) >= {"numpy", "pin", "coal", "ompl", "torch", "mujoco"}
    assert prov["versions"]["numpy"] == np.__version__
    assert prov["git"]["commit"] is None or re.fullmatch(r"[0-9a-f]{40}", prov["git"]["commit"])
    assert doc["config"]["trials"] == 1 and doc["config"]["seed"] == 1
    assert doc["summary"], "no summary rows"
    trials = doc["trials"]
    assert [t["scene"] for t in trials if t["index"] == 0]
    for t in trials:
        assert set(t) >= TRIAL_KEYS, TRIAL_KEYS - set(t)
        assert t["executed"] is (name in EXECUTED)
        if t["executed"]:
            assert set(t) >= EXECUTION_KEYS, EXECUTION_KEYS - set(t)
            assert isinstance(t["task_success"], bool)
        else:
            assert t["task_success"] is None
        if name != "stress":  # stress runs the farthest candidates, whatever their seed
            assert t["seed"] == doc["config"]["seed"] + t["index"]
    planners = PLANNERS_RUN.get(name, ("learned-filter",) if name == "checker" else ("crrtc",))
    per_row = 2 if name == "checker" else 1  # checker: both thresholds
    assert len(trials) == len(_scenes(name)) * len(planners) * per_row
    assert {(t["planner"], t["scene"]) for t in trials} == {
        (p, s) for p in planners for s in _scenes(name)
    }


@pytest.mark.parametrize("name", list(EXPERIMENTS))
def test_table_has_a_row_per_planner_and_scene_beside_the_paper(runs, name):
    text = (runs / name / "table.md").read_text(encoding="utf-8")
    # the heading says the size the table was made at, and the paper's where it differs
    paper = experiment(name).default_trials
    assert text.splitlines()[0].endswith(f": 1 (the paper: {paper})" if paper != 1 else ": 1")
    header, rows = _tables(text)[0]
    assert "paper" in header and header.index("paper") > 1
    if name == "analytical_50":
        labels = [PLANNER_LABELS[p].display for p in ("crrtc", "crrtc-paper")]
        assert {(r[0], r[1]) for r in rows} == {(s, n) for s in SCENES for n in labels}
        assert header[2:4] == ["success", "paper"] and all(r[3] in ("50/50", "45/50") for r in rows)
        return
    if name == "checker":
        sources = {"projected", "failed_projection", "hard_negative", "uniform"}
        groups = {*SCENES, "supine+seated"}
        assert {(r[0], r[1]) for r in rows} == {(g, s) for g in groups for s in sources}
        projected = [r for r in rows if r[1] == "projected"]
        assert all(r[header.index("paper", 4)] == "0.783" for r in projected)
        return
    want = {(PLANNER_LABELS[p].display, s) for p in PLANNERS_RUN[name] for s in _scenes(name)}
    derived = {PLANNER_LABELS[k].display: k for k, v in PLANNER_LABELS.items() if v.derived}
    assert {(r[0], r[1]) for r in rows if r[0] not in derived} == want
    assert header[header.index("task success") + 1] == "paper"
    doc = _doc(runs, name)
    key = "task_success" if name in EXECUTED else "initial_plan_success"
    column = header.index(key.replace("_", " "))
    for r in rows:  # the table's count is the trials' (a derived row's: its own row's admitted)
        label = next(k for k, v in PLANNER_LABELS.items() if v.display == r[0])
        own = PLANNER_LABELS[label].paper_configuration_of if r[0] in derived else label
        ts = [t for t in doc["trials"] if t["planner"] == own and t["scene"] == r[1]]
        if r[0] in derived:
            ts = [t for t in ts if t["original_goal_admitted"]]
        assert r[column] == f"{sum(t[key] for t in ts)}/{len(ts)}"
    if name not in EXECUTED:
        assert all(r[header.index("task success")] == "—" for r in rows)


@pytest.mark.parametrize("name", list(EXPERIMENTS))
def test_plots_are_written_and_not_blank(runs, name):
    import matplotlib.image

    for plot in PLOTS[name]:
        path = runs / name / f"{plot}.png"
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", path
        pixels = matplotlib.image.imread(path)
        assert pixels.shape[0] > 100 and pixels.std() > 0.01, f"{path} is blank"


def test_analytical_trial_is_m4c_plan_with_its_seed(runs):
    from planners import plan, sample_goal

    for t in _doc(runs, "analytical_50")["trials"]:
        system = system_of(t["scene"])
        goal = sample_goal(system, np.random.default_rng(t["seed"]))
        np.testing.assert_array_equal(goal, t["goal"])
        spec = PLANNER_LABELS[t["planner"]]  # ours, and the paper's configuration
        r = plan(
            system,
            system.rest_state(),
            goal,
            seed=t["seed"],
            time_limit_s=5.0,
            space=spec.space,
            projector=spec.projector,
        )
        assert digest(r.path) == t["path_sha256"]


def test_the_default_planner_solves_the_easy_trials(runs):
    """The frame's tests would pass on trials that all fail: these (goal seed 1 of each scene,
    solved by the default planner in a few ms) must succeed, and executed ones reach the goal."""
    for name in ("analytical_50", "compare", "execute_50"):
        trials = [t for t in _doc(runs, name)["trials"] if t["planner"] == "crrtc"]
        assert {t["scene"] for t in trials} == set(_scenes(name))
        assert all(t["initial_plan_success"] for t in trials), name
        if name in EXECUTED:
            assert all(t["task_success"] for t in trials), [t["reason"] for t in trials]


def test_compare_runs_every_planner_on_the_same_queries(runs):
    trials = _doc(runs, "compare")["trials"]
    for scene in _scenes("compare"):
        goals = {tuple(t["goal"]) for t in trials if t["scene"] == scene}
        assert len(goals) == 1, f"{scene}: planners saw different goals"


def test_stress_runs_the_farthest_candidates(runs):
    doc = _doc(runs, "stress")
    for scene in SCENES:
        cands = [c for c in doc["candidates"] if c["scene"] == scene]
        assert len(cands) == 3
        chosen = [c for c in cands if c["chosen"]]
        assert [c["displacement_m"] for c in chosen] == [max(c["displacement_m"] for c in cands)]
        t = next(t for t in doc["trials"] if t["scene"] == scene)
        assert t["seed"] == chosen[0]["seed"]
        # the displacement, measured at the arm's grasp frame (the same point on the manifold)
        system = system_of(scene)
        m = system.model
        rest = m.transform_grasp_human_to_world(system.rest_state()).translation
        goal = m.transform_grasp_human_to_world(np.array(t["goal"])).translation
        assert abs(np.linalg.norm(goal - rest) - chosen[0]["displacement_m"]) < 1e-5
        assert abs(t["ee_displacement_m"] - chosen[0]["displacement_m"]) < 1e-12


def test_checker_scores_agree_with_the_checkpoint_on_the_data(runs):
    from learn import Dataset, load_checkpoint

    doc = _doc(runs, "checker")
    for score in doc["scores"]:
        data = Dataset.concatenate([Dataset.load(p) for p in score["data"]])
        ckpt = load_checkpoint(score["checkpoint"])
        probs, _ = ckpt.net.predict(data.x)
        f1 = score["metrics"]["f1"]
        assert sum(r["samples"] for r in f1["per_source"].values()) == len(data)
        pred = probs >= ckpt.thresholds["f1"]
        assert f1["accuracy"] == pytest.approx(float((pred == data.valid).mean()), abs=1e-12)
        assert f1["recall"] == pytest.approx(float(pred[data.valid].mean()), abs=1e-12)


def test_report_links_every_table_and_plot_and_says_where_we_differ(runs):
    text = (runs / "report.md").read_text(encoding="utf-8")
    links = re.findall(r"\]\(([^)]+)\)", text)
    for name in ("analytical_50", "checker", "onpolicy_50"):
        assert f"{name}/table.md" in links and f"{name}/planning_time.png" in links
    for link in links:
        assert (runs / link).is_file(), link
    diffs = text.split("## Where we differ from the paper, and what measures why", 1)[1]
    # a difference is split by the ablation row where there is one, and said unmeasured elsewhere
    measured = re.findall(
        r"^- `analytical_50`, .+ \(crrtc-paper\), so the configuration .+\.$", diffs, re.M
    )
    assert measured, diffs
    assert all(
        "the paper's configuration on our code" in line
        or "no ablation row measures why" in line
        or "so the difference is everything else" in line
        for line in diffs.splitlines()
        if line.startswith("- `")
    )
    built = json.loads((runs / "artefacts" / "built.json").read_text(encoding="utf-8"))
    assert built["sizes"]["positives"] == 20 and built["sizes"]["negatives"] == 100
    assert "20 positives and 100 negatives" in text


def test_python_m_entry_gives_the_same_results(runs, tmp_path, capsys):
    from eval.experiments import analytical_50

    argv = ["--trials", "1", "--seed", "1", "--projection-attempts", "8", "--time-limit", "5.0"]
    assert analytical_50.main([*argv, "--out", str(tmp_path), "--no-progress"]) == 0
    ours = json.loads((tmp_path / "results.json").read_text(encoding="utf-8"))
    theirs = _doc(runs, "analytical_50")
    assert json.dumps(strip_timings(ours)) == json.dumps(strip_timings(theirs))
    assert ours["provenance"]["command"].startswith("m4c eval analytical_50 ")
    assert "wrote" in capsys.readouterr().out


def test_ray_gives_byte_identical_results(runs, tmp_path, ray_session):
    argv = ["eval", "analytical_50", "--trials", "1", "--seed", "1", "--projection-attempts", "8"]
    argv += ["--time-limit", "5.0", "--executor", "ray", "--out", str(tmp_path), "--no-progress"]
    args = build_parser().parse_args(argv)
    with RayTrialPool(progress=False) as ray_executor:
        assert ray_executor.workers == 2
        written = run_experiment(experiment("analytical_50"), args, ray_executor)
    ours = json.loads(written.results.read_text(encoding="utf-8"))
    assert ours["provenance"]["executor"] == {"name": "ray", "workers": 2}
    theirs = _doc(runs, "analytical_50")
    assert json.dumps(strip_timings(ours), indent=1) == json.dumps(strip_timings(theirs), indent=1)


def test_executors_keep_item_order_and_raise_a_trial_error(ray_session):
    items = list(range(7))
    with LocalTrialPool(2, progress=False) as local:
        assert local.map(_square, items) == [x * x for x in items]
        with pytest.raises(ValueError, match="three"):
            local.map(_fail_on_3, items)
    with RayTrialPool(progress=False) as ray_executor:
        assert ray_executor.map(abs, [-3, 2, -1]) == [3, 2, 1]
        with pytest.raises(ValueError):
            ray_executor.map(int, ["1", "x"])


def test_executor_arguments_are_checked():
    with pytest.raises(UnknownNameError):
        make_trial_pool("dask")
    with pytest.raises(ArgumentError, match="--address"):
        make_trial_pool("local", address="10.0.0.1:6379")
    with pytest.raises(ArgumentError, match="--workers"):
        LocalTrialPool(0)


@pytest.mark.parametrize(
    "argv",
    [
        ["analytical_50", "--trials", "0"],
        ["analytical_50", "--address", "10.0.0.1:6379"],
        ["compare", "--checkpoint", "/nonexistent/checker.pt"],
        # a scene of one's own (here a copy of a built-in one by path): no checker is shipped
        ["compare", "--planners", "learned-filter", "--scenes", str(OWN_SCENE)],
        ["compare", "--planners", "crrtc", "--disturbance", "earthquake"],
        ["onpolicy_50", "--checkpoint", "/nonexistent/op.pt"],
        ["checker", "--checkpoint", "/nonexistent/c.pt", "--data", "/nonexistent/d.npz"],
        ["nosuch"],
    ],
)
def test_bad_arguments_exit_2_with_one_line_before_any_work(argv, tmp_path, capsys):
    out = tmp_path / "out"
    assert cli_main(["eval", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("m4c: error: ") and "\n" not in err, err
    assert not (out / "results.json").exists()


def test_out_that_is_a_file_exits_2(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert cli_main(["eval", "analytical_50", "--out", str(f)]) == 2
    assert "--out" in capsys.readouterr().err


def test_m4c_dataset_on_ray_gives_the_same_dataset(ray_session):
    """`m4c dataset` runs its chunks on the experiments' executor (Ray here): same seed, same
    arrays as the default forked processes."""
    from learn.dataset import DatasetConfig, generate_dataset
    from toolkit import load_scene

    scene = load_scene("seated")
    config = DatasetConfig(positives=20, negatives=60, chunk_size=20, workers=2)
    local = generate_dataset(scene, config, seed=5, progress=False)
    with RayTrialPool(progress=False) as ray_executor:
        remote = generate_dataset(scene, config, seed=5, progress=False, map_fn=ray_executor.map)
    assert local.digest() == remote.digest()
