"""The diagnostics under benchmarks/scripts run on eval records and compute what they print."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from adaptgrasp.sim.physics import NOMINAL, PARAM_NAMES

SCRIPTS = Path(__file__).resolve().parents[1] / "benchmarks" / "scripts"


def test_failure_breakdown_rates_by_family_and_physics_quartile(tmp_path):
    records = []
    for i in range(40):  # slips only on prisms, and only in the top mass quartile
        family = "tri_prism" if i % 2 else "box"
        mass = 0.6 + i / 40
        physics = {name: getattr(NOMINAL, name) for name in PARAM_NAMES} | {"mass_scale": mass}
        slip = family == "tri_prism" and i >= 30
        records.append({"object_id": f"{family}/{i}", "physics": physics, "success": not slip,
                        "failure": "slip" if slip else "none"})
    folder = tmp_path / "eval"
    folder.mkdir()
    (folder / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    out = subprocess.run([sys.executable, str(SCRIPTS / "failure_breakdown.py"), str(folder)], check=True,
                         capture_output=True, text=True).stdout
    result = json.loads(out)
    assert result["episodes"] == 40 and result["rate"] == 5 / 40
    assert result["by_family"]["box"]["rate"] == 0.0 and result["by_family"]["tri_prism"]["rate"] == 0.25
    assert result["by_physics_quartile"]["mass_scale"]["rate"] == [0.0, 0.0, 0.0, 0.5]
    bad = subprocess.run([sys.executable, str(SCRIPTS / "failure_breakdown.py"), str(tmp_path)],
                         capture_output=True, text=True)
    assert bad.returncode != 0 and "not an `adaptgrasp eval` folder" in bad.stderr


def _script(name, *args, check=True):
    return subprocess.run([sys.executable, str(SCRIPTS / name), *map(str, args)], check=check,
                          capture_output=True, text=True)


def test_sustained_threshold_odds_are_certain_at_the_extremes():
    out = _script("sustained_threshold_odds.py", "--p", 1.0, 0.5, "--steps", 20000, "--sustain", 5000,
                  "--trials", 3).stdout
    rows = {r["p"]: r["P(N_tau exists), W=5000"] for r in json.loads(out)["rows"]}
    assert rows == {1.0: 1.0, 0.5: 0.0}
    bad = _script("sustained_threshold_odds.py", "--p", 1.5, check=False)
    assert bad.returncode != 0 and "--p values" in bad.stderr


def test_oracle_ceiling_replays_the_study_episodes_and_skips_observation_shifts(tmp_path):
    from adaptgrasp.evaluation.evaluate import EVAL_SEED
    from adaptgrasp.learning.config import TrainConfig
    from adaptgrasp.sim.scripted import ScriptedController
    from adaptgrasp.sim.task import GraspLiftEnv

    run = tmp_path / "runs" / "latent_env_seed0"
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps(TrainConfig().to_dict()))
    study = tmp_path / "study.toml"
    study.write_text(f'out = "{tmp_path / "study"}"\nruns = ["{run}"]\n'
                     '[[eval]]\nname = "grid"\nsweep = ["mass_scale=0.6,1.6"]\nepisodes = 3\n'
                     '[[eval]]\nname = "noisy_e"\ne_noise = 0.1\nepisodes = 2\n')
    result = json.loads(_script("oracle_ceiling.py", study).stdout)
    grid, noisy = result["evaluations"]
    assert noisy["name"] == "noisy_e" and "e_noise" in noisy["skipped"]
    env = GraspLiftEnv(TrainConfig().task_config())
    for cell, mass in zip(grid["cells"], (0.6, 1.6)):
        assert cell["physics"] == {"mass_scale": mass} and cell["policy_mean"] is None
        for mode in ("fixed", "adaptive"):
            controller, wins = ScriptedController(mode), 0
            for seed in range(EVAL_SEED, EVAL_SEED + 3):  # EvalSpec's default seed set
                env.reset(seed=seed, options={"physics": {"mass_scale": mass}})
                controller.reset(env)
                done = False
                while not done:
                    _, _, terminated, truncated, info = env.step(controller.act(env))
                    done = terminated or truncated
                wins += info["success"]
            assert cell[f"oracle_{mode}"] == round(wins / 3, 4)
    # The third episode's object slips out of the oracle's grip: the comparison above is not all ones.
    assert grid["cells"][0]["oracle_fixed"] < 1


def test_training_windows_count_episodes_success_and_failures_per_window(tmp_path):
    run = tmp_path / "run_seed0"
    run.mkdir()
    # one episode per 100 steps up to 40k; every 4th fails by slip, and from 30k on every other one (no_grasp, run
    # to the default horizon of 50 steps; the rest end after 20)
    lines = ["step,success,return,length,failure"]
    for i in range(1, 401):
        step = 100 * i
        failure = "slip" if i % 4 == 0 else "no_grasp" if step > 30_000 and i % 2 else ""
        lines.append(f"{step},{int(not failure)},1.0,{50 if failure == 'no_grasp' else 20},{failure}")
    (run / "episodes.csv").write_text("\n".join(lines) + "\n")
    result = json.loads(_script("training_windows.py", run, "--window", "20000:30000", "--window", "30000:40000",
                                "--tau", "0.72").stdout)["run_seed0"]
    assert result["steps"] == 40_000 and result["episodes"] == 400
    assert result["rolling_success_100"] == {"20k": 0.75, "40k": 0.25}
    # S(n) >= 0.75 at every 1k point up to 30k; at 31k the window holds 70 successes of 100, below 0.72
    assert result["longest_stretch_at_or_above_tau_steps"] == 30_000
    assert result["windows"]["20k-30k"]["share_of_S_at_or_above_tau"] == 1.0
    window = result["windows"]["30k-40k"]
    assert window == {"episodes": 100, "mean_success": 0.25, "failures": {"no_grasp": 50, "slip": 25},
                      "failures_at_horizon": 50, "share_of_S_at_or_above_tau": 0.0}
    # a run whose config sets a longer horizon: none of those episodes reached it
    (run / "config.json").write_text(json.dumps({"task": {"horizon": 60}}))
    longer = json.loads(_script("training_windows.py", run, "--window", "30000:40000").stdout)["run_seed0"]
    assert longer["windows"]["30k-40k"]["failures_at_horizon"] == 0
    bad_tau = _script("training_windows.py", run, "--tau", "1.5", check=False)
    assert bad_tau.returncode != 0 and "--tau must lie in (0, 1]" in bad_tau.stderr
    bad = _script("training_windows.py", run, "--window", "5:1", check=False)
    assert bad.returncode != 0 and "FROM < TO" in bad.stderr
    missing = _script("training_windows.py", tmp_path, check=False)
    assert missing.returncode != 0 and "no episodes.csv" in missing.stderr


def test_training_windows_adds_the_last_100k_only_when_no_given_window_reaches_the_end(tmp_path):
    run = tmp_path / "run_seed1"
    run.mkdir()
    # the last episode ends 8 steps short of 250k, as vectorized runs do
    lines = ["step,success,return,length,failure"] + [f"{min(1000 * i, 249_992)},1,1.0,20," for i in range(1, 251)]
    (run / "episodes.csv").write_text("\n".join(lines) + "\n")
    default = json.loads(_script("training_windows.py", run).stdout)["run_seed1"]["windows"]
    assert list(default) == ["70k-100k", "149k-249k"]
    given = json.loads(_script("training_windows.py", run, "--window", "150000:250000").stdout)["run_seed1"]["windows"]
    assert list(given) == ["150k-250k"]


def test_grasp_features_slip_rate_per_tercile():
    sys.path.insert(0, str(SCRIPTS))
    try:
        from grasp_features import slip_by_tercile
    finally:
        sys.path.remove(str(SCRIPTS))
    # nine held episodes; only the three with the most lateral motion slip; one episode never held (no features)
    rows = [{"outcome": "slip" if i >= 6 else "success", "lateral_cmd": i / 10, "lift_cmd": 1.0} for i in range(9)]
    rows.append({"outcome": "no_grasp"})
    result = slip_by_tercile(rows)
    assert result["lateral_cmd"]["slip_rate"] == [0.0, 0.0, 1.0]
    assert result["lateral_cmd"]["edges"] == [0.2667, 0.5333]
    assert "grasp_dz" not in result  # no episode has it


def test_grasp_features_slip_rate_per_count():
    sys.path.insert(0, str(SCRIPTS))
    try:
        from grasp_features import slip_by_count
    finally:
        sys.path.remove(str(SCRIPTS))
    # bumping the object with one pad for 2 or more steps before the hold: those slip
    rows = [{"outcome": "slip" if n >= 2 else "success", "one_pad_steps": n, "regrasps": 1, "tipped": 0}
            for n in (0, 0, 1, 1, 2, 3, 5)] + [{"outcome": "no_grasp"}]
    result = slip_by_count(rows)
    assert result["one_pad_steps"] == {"0": {"episodes": 2, "slip_rate": 0.0}, "1": {"episodes": 2, "slip_rate": 0.0},
                                       "2": {"episodes": 1, "slip_rate": 1.0}, "3+": {"episodes": 2, "slip_rate": 1.0}}
    assert result["regrasps"] == {"1": {"episodes": 7, "slip_rate": 0.4286}}


def test_grasp_features_mean_grip_samples_every_dimension_but_the_grippers():
    sys.path.insert(0, str(SCRIPTS))
    try:
        from _run import mixed_action
        from grasp_features import policy_actor
    finally:
        sys.path.remove(str(SCRIPTS))

    class Policy:  # mean (0.1, 0.2, 0.3, 0.9); a sample adds 1 to every dimension
        def predict(self, obs, deterministic):
            mean = np.array([0.1, 0.2, 0.3, 0.9])
            return (mean if deterministic else mean + 1.0), None

    obs = np.zeros(3)
    assert np.allclose(policy_actor(Policy(), sampled=False)(obs), [0.1, 0.2, 0.3, 0.9])
    assert np.allclose(policy_actor(Policy(), sampled=True)(obs), [1.1, 1.2, 1.3, 1.9])
    assert np.allclose(policy_actor(Policy(), sampled=True, mean_grip=True)(obs), [1.1, 1.2, 1.3, 0.9])
    assert np.allclose(mixed_action(Policy(), obs, sample_motion=False, sample_grip=True), [0.1, 0.2, 0.3, 1.9])
    holding = [False]
    still = policy_actor(Policy(), sampled=True, still_when=lambda: holding[0])
    assert np.allclose(still(obs), [1.1, 1.2, 1.3, 1.9])
    holding[0] = True  # from the first hold on, the horizontal commands are zeroed
    assert np.allclose(still(obs), [0.0, 0.0, 1.3, 1.9])


def test_grasp_features_records_the_oracles_grasp_and_pairs_episodes(tmp_path, tiny_state_run):
    run = tiny_state_run(tmp_path / "run", 200)
    result = json.loads(_script("grasp_features.py", run, "--episodes", 3).stdout)
    assert result["episodes"] == 3 and result["policy_actions"] == "deterministic"
    for mode in ("fixed", "adaptive"):
        assert sum(result["paired_outcomes"][mode].values()) == 3
        assert sum(result["oracles"][mode]["outcomes"].values()) == 3
    # the oracle closes fully and holds still sideways while it lifts
    held = result["oracles"]["fixed"]["medians_by_outcome"]["success"]
    assert held["grip_cmd"] == 1.0 and held["lateral_cmd"] == 0.0 and abs(held["grasp_dxy"]) < 0.01
    # it closes standing still, after a clean approach: no bumping, one grasp, nothing tipped
    assert held["z_cmd_at_close"] == 0.0 and held["xy_cmd_at_close"] == 0.0 and held["regrasps"] == 1
    assert held["tip_before_hold"] > -0.003 and held["tipped"] == 0
    assert set(result["action_noise"]) == {"far", "near", "held"}
    assert all(0 < s < 10 for phase in result["action_noise"].values() for s in phase.get("pre_tanh_std", []))
    raised = json.loads(_script("grasp_features.py", run, "--episodes", 2, "--grasp-raises", 0.01).stdout)
    higher = raised["oracles"]["adaptive, grasp 10 mm higher"]["medians_by_outcome"]
    usual = raised["oracles"]["adaptive"]["medians_by_outcome"]
    # nominal physics: both lift the object, the raised oracle from ~10 mm higher on it
    assert abs(usual["success"]["grasp_dz"] - higher["success"]["grasp_dz"] - 0.01) < 0.003
    bad = _script("grasp_features.py", run, "--episodes", 0, check=False)
    assert bad.returncode != 0 and "--episodes must be >= 1" in bad.stderr
    lone = _script("grasp_features.py", run, "--mean-grip", check=False)
    assert lone.returncode != 0 and "--mean-grip needs --sampled" in lone.stderr
    low = _script("grasp_features.py", run, "--grasp-raises", -0.01, check=False)
    assert low.returncode != 0 and "--grasp-raises must lie in [0, 0.05] m" in low.stderr


def test_grip_force_ceiling_scales_each_grippers_force_and_replays_the_same_episodes():
    import dataclasses

    from adaptgrasp.sim.grippers import GripperRanges
    from adaptgrasp.sim.scripted import ScriptedController, run_episodes
    from adaptgrasp.sim.task import GraspLiftEnv

    result = json.loads(_script("grip_force_ceiling.py", "--scales", 2, "--episodes", 3, "--hard-episodes", 2,
                                "--workers", 1).stdout)
    (row,) = result["rows"]
    assert row["scale"] == 2.0 and row["grip_force_range_n"] == [5.0, 10.0]
    assert set(row["hard_corner"]) == set(result["controllers"]) == {"fixed_fast", "fixed_slow", "adaptive"}
    strong = dataclasses.replace(GripperRanges(), grip_force=(5.0, 10.0))
    envs = {k: GraspLiftEnv(snapshot=False, gripper_ranges=r) for k, r in (("nominal", GripperRanges()),
                                                                             ("strong", strong))}
    grippers = {k: (env.reset(seed=result["seed"]), env.gripper)[1] for k, env in envs.items()}
    assert grippers["strong"].grip_force == 2 * grippers["nominal"].grip_force  # the same gripper, twice the force
    assert grippers["strong"].finger_length == grippers["nominal"].finger_length
    records = run_episodes(envs["strong"], ScriptedController("adaptive"), 3, result["seed"])
    assert row["randomized"]["adaptive"]["success_rate"] == sum(r["success"] for r in records) / 3
    bad = _script("grip_force_ceiling.py", "--scales", 0, check=False)
    assert bad.returncode != 0 and "--scales must lie in [0.25, 10]" in bad.stderr


def test_diagnostics_rebuild_the_runs_observation(tmp_path, tiny_state_run):
    """_run.load_run gives the policy what it saw in training (here a task without randomized physics), not the
    default task."""
    run = tiny_state_run(tmp_path / "run", 200)
    sys.path.insert(0, str(SCRIPTS))
    try:
        from _run import load_run
    finally:
        sys.path.remove(str(SCRIPTS))
    config, policy, env = load_run(str(run))
    assert not config.task.randomize_physics and not env.unwrapped.config.randomize_physics
    assert env.observation_space == policy.observation_space
    env.close()


def test_frozen_critic_benchmark_finds_both_ways_bit_identical_and_refuses_bad_counts():
    result = json.loads(_script("frozen_critic.py", "--repeats", 1, "--updates", 1, "--check-updates", 2,
                                "--no-visual").stdout)
    assert [(row["learner"], row["torch_threads"]) for row in result["rows"]] == [
        ("split_entropy_sac_held_target_mlp", 1), ("split_entropy_sac_held_target_mlp", 2)]
    assert all(row["bit_identical_after_check_updates"] is True for row in result["rows"])
    assert all(row["median_ms_per_update"]["frozen"] > 0 for row in result["rows"])
    bad = _script("frozen_critic.py", "--updates", 0, check=False)
    assert bad.returncode != 0 and "--updates must be >= 1, got 0" in bad.stderr


def test_update_floor_counts_the_updates_matrix_products_and_their_flops():
    result = json.loads(_script("update_floor.py", "--updates", 2, "--repeats", 1, "--gemm-repeats", 2).stdout)
    assert [row["torch_threads"] for row in result["rows"]] == [1, 2]
    for row in result["rows"]:
        # per update, 256 x 256 hidden layers: the two critics and their targets, the actor twice, and the backward
        # passes of the critic loss and the actor loss; every product lands in the table with its FLOPs
        big = [g for g in row["gemms"] if g["input_shapes"][-2:] == [[256, 256], [256, 256]]]
        assert sum(g["calls_per_update"] for g in big) == 16
        flops = sum(g["calls_per_update"] * 2 * np.prod(g["input_shapes"][-2]) * g["input_shapes"][-1][-1]
                    for g in row["gemms"])
        assert abs(flops / 1e9 - row["gemm_gflop_per_update"]) < 1e-3
        assert 0 < row["gemm_ms_per_update_at_measured_speed"] and 0 < row["update_ms_median"]
    bad = _script("update_floor.py", "--gemm-repeats", 0, check=False)
    assert bad.returncode != 0 and "--gemm-repeats must be >= 1, got 0" in bad.stderr




def test_seed_summary_reports_each_arms_window_success_sustained_threshold_and_held_out_success(tmp_path):
    """Synthetic run folders with known episode outcomes and eval folders with known records."""
    import csv

    from adaptgrasp.learning.config import TrainConfig

    def run(name, variant, seed, late_success):
        folder = tmp_path / name
        folder.mkdir()
        (folder / "config.json").write_text(json.dumps(TrainConfig(variant=variant, seed=seed,
                                                                   total_steps=200_000).to_dict()))
        with (folder / "episodes.csv").open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["step", "success", "return", "length", "failure"])
            for i in range(4_000):  # one episode per 50 steps: failing for the first 100k, then late_success
                step = (i + 1) * 50
                success = step > 100_000 and (i % 100) < 100 * late_success
                writer.writerow([step, int(success), 1.0, 50, "" if success else "slip"])
        return folder

    def evaluation(name, folder, successes):
        out = tmp_path / name
        out.mkdir()
        records = [{"cell": 0, "seed": i, "success": s, "return": float(s), "length": 10, "failure": "none" if s
                    else "slip"} for i, s in enumerate(successes)]
        (out / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
        (out / "summary.json").write_text(json.dumps({
            "run": str(folder), "variant": "x", "seed": 0, "policy_step": 200_000, "episodes": len(records),
            "success_rate": sum(successes) / len(records), "success_ci95": [0, 1], "spec": {"episodes": 4},
            "cells": [{"physics": {}, "outcome_rates": {}}], "train_config": json.loads((folder / "config.json")
                                                                                          .read_text())}))
        return out

    env_runs = [run(f"env{s}", "latent_env", s, 1.0) for s in (0, 1)]
    latent_runs = [run(f"lat{s}", "latent", s, 0.9) for s in (0, 1)]
    evals = [evaluation(f"e_env{s}", r, [True, True, True, True]) for s, r in enumerate(env_runs)]
    evals += [evaluation(f"e_lat{s}", r, [True, False, True, False]) for s, r in enumerate(latent_runs)]
    result = json.loads(_script("seed_summary.py", *env_runs, *latent_runs, "--evals", *evals).stdout)
    env, latent = result["arms"]["latent_env"], result["arms"]["latent"]
    assert env["window_training_success"]["mean"] == 1.0 and latent["window_training_success"]["mean"] == 0.9
    assert env["seeds"][0]["window"] == [100_000, 200_000]  # the last 100k of the run
    assert env["W50k_met"] == "2/2" and env["N_0.95_W50k_median"] is not None and latent["W50k_met"] == "0/2"
    assert (env["held_out_success"]["mean"], latent["held_out_success"]["mean"]) == (1.0, 0.5)
    paired = result["paired_held_out"]
    assert (paired["a_arm"], paired["b_arm"]) == ("latent_env", "latent")
    assert paired["success"]["difference"] == 0.5


def test_squeeze_window_bound_finds_no_value_where_the_crush_limit_clears_every_floor():
    sys.path.insert(0, str(SCRIPTS))
    try:
        import squeeze_window_bound as bound
    finally:
        sys.path.pop(0)
    rng = np.random.default_rng(0)
    # crushing forces far above every hold: one squeeze serves all, knowing e is worth nothing
    clear = bound.probe(rng, 20_000, 1.0, (200.0, 400.0), "mean")
    assert clear["aware"] == clear["blind"] == 1.0 and clear["value_of_context"] == 0.0
    # crushing forces inside the holds' spread: value appears, and only with contexts no one can solve
    overlap = bound.probe(rng, 20_000, 3.0, (1.0, 30.0), "geometric")
    assert overlap["value_of_context"] > 0.05 and overlap["aware_worst_cell"] < 0.9
    bad = _script("squeeze_window_bound.py", "--samples", 10, check=False)
    assert bad.returncode != 0 and "--samples must be >= 1000" in bad.stderr


def _eval_folder(root, name, variant, successes, gravities, e_mode="true"):
    from adaptgrasp.learning.config import TrainConfig

    folder = root / name
    folder.mkdir()
    records = [{"cell": 0, "seed": 5_000_000 + i, "success": bool(s), "failure": "none" if s else "crushed",
                "physics": {"gravity_z": g, "mu_obj": 0.4, "mass_scale": 1.0}}
               for i, (s, g) in enumerate(zip(successes, gravities))]
    (folder / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    summary = {"run": "", "seed": 0, "success_rate": float(np.mean(successes)), "spec": {"e_mode": e_mode},
               "train_config": TrainConfig(variant=variant).to_dict()}
    (folder / "summary.json").write_text(json.dumps(summary))
    return folder


def test_context_gain_pairs_episodes_bins_them_by_gravity_and_measures_the_shuffled_drop(tmp_path):
    gravities = [-9.0] * 10 + [-0.2] * 10  # A wins only at low gravity: 8 of its 10 there against B's 3
    a = _eval_folder(tmp_path, "a", "latent_env", [1] * 10 + [1] * 8 + [0] * 2, gravities)
    b = _eval_folder(tmp_path, "b", "latent", [1] * 10 + [1] * 3 + [0] * 7, gravities)
    shuffled = _eval_folder(tmp_path, "s", "latent_env", [1] * 10 + [0] * 10, gravities, e_mode="stale")
    result = json.loads(_script("context_gain.py", "--a", a, "--b", b, "--a-shuffled", shuffled,
                                "--figure", tmp_path / "gain.png").stdout)
    assert result["paired"]["difference"] == 0.25 and result["paired"]["pairs"] == 20
    rows = result["by_gravity_mu_obj"]["cells"]
    assert rows[0][1]["difference"] == 0.0 and rows[3][1]["difference"] == 0.5  # Earth row, small-body row
    assert rows[1][1] is None and rows[0][0] is None
    assert result["failures_by_gravity_b"]["-0.3..-0.1"]["crushed"] == 0.7
    assert result["shuffled_e_drop"]["difference"] == 0.4  # wrong e costs A 8 of its 20
    assert (tmp_path / "gain.png").stat().st_size > 10_000


def test_gap_recovered_is_the_share_of_the_privileged_gap_on_shared_episodes(tmp_path):
    gravities = [-1.0] * 20
    hist = _eval_folder(tmp_path, "h", "latent_hist", [1] * 15 + [0] * 5, gravities, e_mode="estimated")
    blind = _eval_folder(tmp_path, "b", "latent", [1] * 10 + [0] * 10, gravities)
    privileged = _eval_folder(tmp_path, "p", "latent_env", [1] * 20, gravities)
    result = json.loads(_script("gap_recovered.py", "--hist", hist, "--blind", blind, "--privileged",
                                privileged).stdout)
    assert result["episodes"] == 20 and result["gap"] == 0.5
    assert result["gap_recovered"] == 0.5  # 5 of the 10 episodes the privileged arm adds
    low, high = result["gap_recovered_ci"]
    assert 0.0 < low < 0.5 < high <= 1.0
