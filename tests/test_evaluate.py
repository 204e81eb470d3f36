"""`adaptgrasp eval`: seeded, deterministic episode records under context shift, and the e-saturation report."""

import json

import numpy as np
import pytest

from adaptgrasp.evaluation.evaluate import (
    STALL_TOLERANCE,
    EvalSpec,
    _tail_motion,
    evaluate_run,
    parse_physics,
    read_records,
    run_episodes,
    summarize,
)
from adaptgrasp.learning.variants import ContextShift, make_variant_env
from adaptgrasp.sim.physics import PARAM_NAMES
from adaptgrasp.sim.task import TaskConfig


class AlwaysOpen:
    """Stays where it starts with the gripper open."""

    def predict(self, obs, deterministic=True):
        return np.array([0.0, 0.0, 0.0, -1.0], np.float32), None


class Seeded:
    """A fixed pseudo-random function of the observation: deterministic, but it moves and closes."""

    def predict(self, obs, deterministic=True):
        rng = np.random.default_rng(int(abs(np.asarray(obs).sum()) * 1e4) % 2**32)
        return rng.uniform(-1, 1, 4).astype(np.float32), None


def _env(spec: EvalSpec, base: TaskConfig = TaskConfig()):
    task = base.replace(**spec.task_overrides(base))
    return make_variant_env("state", task, inner=lambda e: ContextShift(e, spec.e_noise, spec.e_mode, spec.seed,
                                                                        parse_physics(spec.e_claim)[0]))


@pytest.mark.parametrize("field, value, match", [
    ("episodes", 0, "episodes"),
    ("objects", "somewhere", "objects"),
    ("grippers", "big", "grippers"),
    ("e_mode", "guess", "e_mode"),
    ("e_noise", -0.1, "e_noise"),
    ("physics", ("mu_obj=lots",), "mu_obj"),
    ("physics", ("friction=0.2",), "accepted names"),
    ("physics", ("mu_obj=0.9:0.1",), "low"),
    ("sweep", ("mu_obj=0.2", "mass_scale=1", "gravity_z=-9"), "at most two"),
    ("fovy", 200.0, "fovy"),
    ("e_claim", ("mu_obj=0.2:0.4",), "e_claim"),
])
def test_bad_spec_names_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        EvalSpec(**{field: value})


def test_sweep_and_grid_cells():
    assert EvalSpec().cells() == [{}]
    grid = EvalSpec(physics=("gravity_z=-9.81",), sweep=("mu_obj=0.2,1.2", "mass_scale=0.6,1.6")).cells()
    assert len(grid) == 4 and all(c["gravity_z"] == -9.81 for c in grid)
    assert {(c["mu_obj"], c["mass_scale"]) for c in grid} == {(0.2, 0.6), (0.2, 1.6), (1.2, 0.6), (1.2, 1.6)}
    with pytest.raises(ValueError, match="both swept"):
        EvalSpec(physics=("mu_obj=0.2",), sweep=("mu_obj=0.2,0.4",))


def test_always_open_policy_scores_zero_as_no_grasp():
    spec = EvalSpec(episodes=4, seed=11)
    records = run_episodes(AlwaysOpen(), _env(spec), spec)
    assert len(records) == 4
    assert all(not r["success"] and r["failure"] == "no_grasp" for r in records)
    summary = summarize(records, spec)
    assert summary["success_rate"] == 0.0
    # it never moves, so every episode ends on an (all but) unchanging observation: stalled
    assert all(r["tail_motion"] < STALL_TOLERANCE for r in records)
    assert summary["stalled_rate"] == 1.0 and summary["stalled_failures"] == {"no_grasp": 4}


def test_tail_motion_is_the_largest_deviation_from_the_final_observation():
    a, b = np.zeros(3), np.ones(3)
    assert _tail_motion([a, b, b]) == 1.0
    assert _tail_motion([b, b + 1e-3, b]) == pytest.approx(1e-3)
    assert _tail_motion([{"image": 1, "p": a}, {"image": 2, "p": a}]) == 0.0  # the snapshot does not count


def test_evaluation_is_deterministic_and_records_round_trip(tmp_path):
    spec = EvalSpec(episodes=3, seed=5, sweep=("mu_obj=0.3,1.0",), e_noise=0.1)
    first = run_episodes(Seeded(), _env(spec), spec)
    again = run_episodes(Seeded(), _env(spec), spec)
    assert first == again and len(first) == 6
    assert all(r["tail_motion"] > STALL_TOLERANCE for r in first)  # it keeps moving
    assert [r["seed"] for r in first] == [5, 6, 7, 5, 6, 7]  # every cell sees the same episodes
    assert [r["physics"]["mu_obj"] for r in first] == [0.3] * 3 + [1.0] * 3
    assert any(r["e"] != r["e_observed"] for r in first)  # the policy saw noisy e; the record keeps the true one
    path = tmp_path / "episodes.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in first))
    assert read_records(path) == first


def test_out_of_range_physics_saturate_e_and_the_summary_says_so():
    spec = EvalSpec(episodes=2, physics=("mu_obj=0.05", "mass_scale=3"))
    records = run_episodes(AlwaysOpen(), _env(spec), spec)
    assert all(r["physics"]["mu_obj"] == 0.05 and r["physics"]["mass_scale"] == 3 for r in records)
    names = list(PARAM_NAMES)
    assert all(r["e"][names.index("mu_obj")] == -1.0 and r["e"][names.index("mass_scale")] == 1.0 for r in records)
    summary = summarize(records, spec)
    assert summary["e_saturated_parameters"] == ["mass_scale", "mu_obj"]
    assert "saturated" in summary["note"]
    inside = EvalSpec(episodes=2, physics=("mu_obj=0.5",))
    assert "note" not in summarize(run_episodes(AlwaysOpen(), _env(inside), inside), inside)


def test_stale_and_zero_context():
    stale = EvalSpec(episodes=3, e_mode="stale")
    records = run_episodes(AlwaysOpen(), _env(stale), stale)
    assert records[0]["e_observed"] == records[0]["e"]  # nothing older to show yet
    assert records[1]["e_observed"] == records[0]["e"] and records[2]["e_observed"] == records[1]["e"]
    zero = EvalSpec(episodes=1, e_mode="zero")
    assert run_episodes(AlwaysOpen(), _env(zero), zero)[0]["e_observed"] == [0.0] * 8


def test_claimed_context_replaces_only_the_claimed_entries():
    claim = EvalSpec(episodes=2, e_claim=("mu_obj=1.2", "mass_scale=0.6"))
    records = run_episodes(AlwaysOpen(), _env(claim), claim)
    mu, mass = PARAM_NAMES.index("mu_obj"), PARAM_NAMES.index("mass_scale")
    for r in records:
        assert r["e_observed"][mu] == pytest.approx(1.0, abs=1e-5)  # 1.2 is the top of the training range
        assert r["e_observed"][mass] == pytest.approx(-1.0, abs=1e-5)  # 0.6 is the bottom
        others = [i for i in range(len(PARAM_NAMES)) if i not in (mu, mass)]
        assert [r["e_observed"][i] for i in others] == [r["e"][i] for i in others]
    assert records[0]["e"] != records[0]["e_observed"]
    with pytest.raises(ValueError, match="e_mode"):
        EvalSpec(e_mode="zero", e_claim=("mu_obj=1.0",))


def test_evaluate_run_writes_records_and_never_overwrites(tmp_path, tiny_state_run):
    run = tmp_path / "run"
    tiny_state_run(run, 200)
    out = tmp_path / "eval"
    summary = evaluate_run(run, out, EvalSpec(episodes=2, grippers="held_out", objects="held_out_families"),
                           progress=False)
    records = read_records(out / "episodes.jsonl")
    assert len(records) == 2 and summary["episodes"] == 2 and summary["policy_step"] == 200
    assert all(r["gripper_id"] >= 100_000 for r in records)
    assert all(r["object_id"].split("/")[0] in ("hex_prism", "superquadric") for r in records)
    assert json.loads((out / "summary.json").read_text())["variant"] == "state"
    with pytest.raises(ValueError, match="already holds"):
        evaluate_run(run, out, EvalSpec(episodes=1), progress=False)
    with pytest.raises(ValueError, match="not a training run"):
        evaluate_run(tmp_path, tmp_path / "other", EvalSpec(episodes=1), progress=False)


def test_a_mesh_folder_with_broken_files_evaluates_the_good_ones_and_reports_the_rest(tmp_path, tiny_state_run,
                                                                                       capsys):
    import trimesh

    from adaptgrasp.cli import main

    run = tiny_state_run(tmp_path / "run", 200)
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    trimesh.creation.box((0.04, 0.03, 0.05)).export(meshes / "crate.obj")
    trimesh.creation.cylinder(radius=0.02, height=0.06).export(meshes / "can.stl")
    (meshes / "nan.obj").write_text("v nan 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 3\n")
    assert main(["eval", str(run), "--out", str(tmp_path / "eval"), "--objects", str(meshes), "--episodes", "4"]) == 0
    printed = capsys.readouterr().out
    assert "skipped 1 mesh file(s)" in printed and "nan.obj: has NaN or infinite vertex coordinates" in printed
    summary = json.loads((tmp_path / "eval" / "summary.json").read_text())
    assert summary["skipped_meshes"] == [{"file": "nan.obj", "reason": "has NaN or infinite vertex coordinates"}]
    records = read_records(tmp_path / "eval" / "episodes.jsonl")
    assert len(records) == 4 and {r["object_id"] for r in records} <= {"mesh/crate", "mesh/can"}
    assert all(r["object_family"] == "mesh" and len(r["object_extents"]) == 3 for r in records)
    # --strict: today's refusal, before any episode
    assert main(["eval", str(run), "--out", str(tmp_path / "strict"), "--objects", str(meshes), "--strict"]) == 2
    assert "nan.obj" in capsys.readouterr().err and not (tmp_path / "strict").exists()


def test_shape_table_bins_success_by_height_width_and_family_beside_the_paired_oracle():
    from adaptgrasp.evaluation.evaluate import shape_table

    def rec(seed, success, height, width, family="box"):
        return {"cell": 0, "seed": seed, "success": success, "object_extents": [0.06, width, height],
                "object_family": family}

    records = [rec(0, False, 0.01, 0.03), rec(1, False, 0.015, 0.03), rec(2, True, 0.025, 0.05),
               rec(3, True, 0.05, 0.05, "mesh")]
    oracle = [{**r, "success": True} for r in records]
    table = shape_table(records, oracle)
    flat, middle, tall = table["height"]
    assert (flat["bin"], flat["episodes"], flat["success"], flat["oracle_success"], flat["gap"]) == \
        ("< 2 cm", 2, 0.0, 1.0, 1.0)
    assert (middle["bin"], middle["episodes"], tall["bin"], tall["gap"]) == ("2-3 cm", 1, ">= 3 cm", 0.0)
    assert [(r["bin"], r["episodes"]) for r in table["width"]] == [("2-4 cm", 2), (">= 4 cm", 2)]
    assert [(r["bin"], r["success"]) for r in table["family"]] == [("box", 0.3333), ("mesh", 1.0)]
    assert table["all"][0]["gap"] == 0.5 and table["all"][0]["gap_ci95"][0] <= 0.5 <= table["all"][0]["gap_ci95"][1]
    assert "oracle_success" not in shape_table(records)["all"][0]  # without the oracle: the policy alone
    with pytest.raises(ValueError, match="not of the same episodes"):
        shape_table(records, oracle[1:])


def test_eval_with_the_oracle_runs_it_on_the_same_episodes(tmp_path, tiny_state_run):
    run = tiny_state_run(tmp_path / "run", 200)
    summary = evaluate_run(run, tmp_path / "eval", EvalSpec(episodes=3, oracle=True), progress=False)
    mine, oracle = (read_records(tmp_path / "eval" / name) for name in ("episodes.jsonl", "oracle.jsonl"))
    assert [(r["seed"], r["object_id"], r["physics"]) for r in mine] == \
        [(r["seed"], r["object_id"], r["physics"]) for r in oracle]
    assert summary["oracle_success_rate"] == np.mean([r["success"] for r in oracle])
    assert summary["by_shape"]["all"][0]["oracle_success"] == round(summary["oracle_success_rate"], 4)
    from adaptgrasp.evaluation.robustness import robustness

    (section,) = robustness([tmp_path / "eval"], tmp_path / "report")["sections"]
    assert section["by_shape"]["state (n_envs=2, gradient_steps=1, batch_size=32, buffer_size=1000, "
                               "learning_starts=100, demo_episodes=0, net_arch=[16, 16], "
                               "task.randomize_physics=False)"]["all"][0]["episodes"] == 3
    assert "Success by target shape" in (tmp_path / "report" / "robustness.md").read_text()


def test_evaluation_runs_the_policy_on_its_runs_task_with_the_shift_on_top(tmp_path, tiny_state_run, monkeypatch):
    from adaptgrasp.learning import variants

    run = tmp_path / "run"
    tiny_state_run(run, 200, reward={"touch": 0.0})
    seen, make = [], variants.make_variant_env
    monkeypatch.setattr(variants, "make_variant_env", lambda *a, **k: seen.append(k["task"]) or make(*a, **k))
    evaluate_run(run, tmp_path / "eval", EvalSpec(episodes=1, clutter=1), progress=False)
    (task,) = seen  # the run's own task (its reward, no physics randomization) under the evaluation's shift
    assert task.reward_weights["touch"] == 0.0 and not task.randomize_physics and task.clutter == 1


def test_evaluate_run_at_a_chosen_policy_step(tmp_path, tiny_state_run):
    run = tmp_path / "run"
    tiny_state_run(run, 400)
    pinned = evaluate_run(run, tmp_path / "at200", EvalSpec(episodes=1), progress=False, step=200)
    newest = evaluate_run(run, tmp_path / "newest", EvalSpec(episodes=1), progress=False)
    assert (pinned["policy_step"], pinned["pinned_step"]) == (200, 200)
    assert (newest["policy_step"], newest["pinned_step"]) == (400, None)
    with pytest.raises(ValueError, match="no policy at step 300"):
        evaluate_run(run, tmp_path / "at300", EvalSpec(episodes=1), progress=False, step=300)
    assert not (tmp_path / "at300").exists()  # refused before any work


def test_the_flat_and_thin_families_are_an_object_set_of_their_own():
    from adaptgrasp.sim.config import TaskConfig
    from adaptgrasp.sim.objects import FLAT_THIN_FAMILIES, TRAIN_FAMILIES

    overrides = EvalSpec(objects="flat_thin").task_overrides(TaskConfig())
    assert overrides["object_families"] == FLAT_THIN_FAMILIES and not set(FLAT_THIN_FAMILIES) & set(TRAIN_FAMILIES)
    from adaptgrasp.sim.task import GraspLiftEnv

    env = GraspLiftEnv(snapshot=False, object_families=overrides["object_families"],
                       object_seeds=overrides["object_seeds"])
    families = {env.reset(seed=s)[1]["object_id"].split("/")[0] for s in range(12)}
    assert families and families <= set(FLAT_THIN_FAMILIES)
    env.close()


def test_a_named_family_set_the_run_trained_on_is_flagged_as_its_training_shapes():
    from adaptgrasp.sim.config import TaskConfig
    from adaptgrasp.sim.objects import (
        EVERYDAY_FAMILIES,
        FLAT_THIN_FAMILIES,
        HELD_OUT_FAMILIES,
    )

    everyday = TaskConfig(object_families=EVERYDAY_FAMILIES)
    assert EvalSpec(objects="flat_thin").seen_in_training(everyday) == list(FLAT_THIN_FAMILIES)
    assert EvalSpec(objects="flat_thin").seen_in_training(TaskConfig()) == []  # the default families: unseen
    assert EvalSpec(objects="flat_thin").seen_in_training(
        TaskConfig(object_families=EVERYDAY_FAMILIES, object_seeds=(500, 700))) == []  # other seeds: unseen
    assert EvalSpec(objects="held_out_seeds").seen_in_training(everyday) == []
    assert EvalSpec(objects="train").seen_in_training(everyday) == []
    with_held_out = TaskConfig(object_families=(*EVERYDAY_FAMILIES, *HELD_OUT_FAMILIES))
    assert EvalSpec(objects="held_out_families").seen_in_training(with_held_out) == list(HELD_OUT_FAMILIES)
