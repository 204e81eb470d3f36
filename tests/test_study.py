"""`adaptgrasp study`: a TOML grid of training and evaluation jobs on local Ray; a rerun does no work."""

import json
import os

import pytest

from adaptgrasp.study import Job, _init_ray, load_study, run_study, stale_evaluations

STUDY = """
[train]
variants = ["state"]
seeds = [0]
total_steps = 200

[train.options]
n_envs = 2
gradient_steps = 1
learning_starts = 100
batch_size = 32
buffer_size = 1000
net_arch = [16, 16]
eval_every = 200
eval_episodes = 1
checkpoint_every = 200
demo_episodes = 0
task = { randomize_physics = false }

[[eval]]
name = "held_out_grippers"
grippers = "held_out"
episodes = 2
"""


@pytest.mark.parametrize("text, match", [
    ("[train]\nvariants = ['pixels']\n[[eval]]\nname='a'\n", "train.variants"),
    ("[train]\noptions = { gama = 0.9 }\n", "unknown TrainConfig fields"),
    ("runs = ['nowhere']\n[[eval]]\nname = 'a'\n", "not a training run folder"),
    ("[[eval]]\nname = 'a'\nepisodes = 0\n", "eval.episodes"),
    ("[[eval]]\nname = 'a'\nwhatever = 1\n", "unknown EvalSpec fields"),
    ("colour = 'red'\n", "unknown keys"),
    ("", "nothing to do"),
    ("[train\n", "study file"),
])
def test_bad_study_files_fail_before_any_job(tmp_path, text, match):
    path = tmp_path / "study.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        load_study(path, tmp_path / "out")


def test_two_job_study_on_local_ray_a_rerun_does_nothing_and_stale_evaluations_are_refused(tmp_path):
    path = tmp_path / "study.toml"
    path.write_text(STUDY)
    out = tmp_path / "study"
    first = run_study(path, out)
    assert len(first["done"]) == 2 and first["skipped"] == []
    run = out / "runs" / "state_seed0"
    assert json.loads((run / "summary.json").read_text())["steps"] == 200
    records = (out / "evals" / "held_out_grippers" / "state_seed0" / "episodes.jsonl").read_text().splitlines()
    assert len(records) == 2 and all(json.loads(r)["gripper_id"] >= 100_000 for r in records)
    assert (out / "robustness" / "robustness.html").exists()
    stamp = (run / "summary.json").stat().st_mtime_ns
    again = run_study(path, out)
    assert again["done"] == [] and len(again["skipped"]) == 2
    assert (run / "summary.json").stat().st_mtime_ns == stamp

    # an evaluation of an older policy than the run's newest is neither skipped (the report would show the old
    # policy) nor redone (that would overwrite it): refused, before any job starts
    evaluation = out / "evals" / "held_out_grippers" / "state_seed0" / "summary.json"
    summary = json.loads(evaluation.read_text())
    assert summary["policy_step"] == 200
    evaluation.write_text(json.dumps({**summary, "policy_step": 100}))
    with pytest.raises(ValueError, match="policy step 100, but .*state_seed0's newest policy is at step 200"):
        run_study(path, out)
    evaluation.write_text(json.dumps(summary))
    longer = tmp_path / "longer.toml"
    longer.write_text(STUDY.replace("total_steps = 200", "total_steps = 400"))
    with pytest.raises(ValueError, match="this study trains .*state_seed0 on to 400"):
        run_study(longer, out)
    assert (run / "summary.json").stat().st_mtime_ns == stamp


def _run_with_policies(folder, steps):
    """A run folder as load_study sees it: its config and the kept policies of its checkpoints."""
    from adaptgrasp.learning.config import TrainConfig

    (folder / "policies").mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps(TrainConfig(variant="state").to_dict()))
    for step in steps:
        (folder / "policies" / f"step_{step}.zip").write_bytes(b"")


def test_a_study_run_entry_can_pin_a_policy_step(tmp_path):
    run = tmp_path / "visual_seed0"
    _run_with_policies(run, [200, 400])
    path = tmp_path / "study.toml"
    path.write_text(f"runs = ['{run}@200', '{run}@400']\n[[eval]]\nname = 'a'\nepisodes = 1\n")
    jobs = load_study(path, tmp_path / "out")["jobs"]
    assert [(job.out.name, job.run, job.step) for job in jobs] == [("visual_seed0@200", run, 200),
                                                                    ("visual_seed0@400", run, 400)]
    for entry, match in ((f"{run}@300", r"study runs: .*no policy at step 300; it has steps \[200, 400\]"),
                         (f"{run}@2e5", "must be an environment step"),
                         (f"{tmp_path}/nowhere@200", "not a training run folder")):
        path.write_text(f"runs = ['{entry}']\n[[eval]]\nname = 'a'\nepisodes = 1\n")
        with pytest.raises(ValueError, match=match):
            load_study(path, tmp_path / "out")

    # a finished evaluation of a pinned step is checked against the pin, not against the run's newest policy
    from adaptgrasp.evaluation.evaluate import EvalSpec

    out = tmp_path / "out" / "evals" / "a" / "visual_seed0@200"
    out.mkdir(parents=True)
    (out / "summary.json").write_text(json.dumps({"policy_step": 200}))
    assert stale_evaluations([Job("eval", out, EvalSpec(), run=run, step=200)]) == []
    (out / "summary.json").write_text(json.dumps({"policy_step": 400}))
    (stale,) = stale_evaluations([Job("eval", out, EvalSpec(), run=run, step=200)])
    assert "policy step 400, but the study pins" in stale


def test_study_training_jobs_take_each_variants_defaults_and_the_given_options(tmp_path):
    path = tmp_path / "study.toml"
    path.write_text("[train]\nvariants = ['latent_env', 'latent']\nseeds = [3]\ntotal_steps = 500\n"
                    "[train.options]\nnet_arch = [16, 16]\ntask = { object_ids = ['box/0'] }\n"
                    "reward = { touch = 0.0 }\n")
    jobs = {job.config.variant: job.config for job in load_study(path, tmp_path / "out")["jobs"]}
    assert jobs["latent_env"].input_e_scale == 0.25 and jobs["latent"].input_e_scale == 1.0
    assert all(c.seed == 3 and c.total_steps == 500 and c.net_arch == (16, 16) for c in jobs.values())
    assert all(c.task.object_ids == ("box/0",) and c.task.randomize_physics for c in jobs.values())
    assert all(c.reward["touch"] == 0.0 and c.reward["lift_speed"] == -3.0 for c in jobs.values())  # over defaults
    path.write_text("[train]\nvariants = ['latent']\nseeds = [0]\ntotal_steps = 500\n"
                    "[train.options]\ntask = { horizon = 30 }\n")
    with pytest.raises(ValueError, match=r"unknown train.task setting\(s\) \['horizon'\]"):
        load_study(path, tmp_path / "out")


def test_local_ray_workers_run_at_the_callers_niceness_not_rays_15(monkeypatch):
    # Ray's default niceness starves study jobs beside any other process on the machine
    import ray

    monkeypatch.delenv("RAY_worker_niceness", raising=False)
    _init_ray(None)
    try:
        worker = ray.get(ray.remote(lambda: os.nice(0)).remote())
    finally:
        ray.shutdown()
    assert worker == os.nice(0)
    assert "RAY_worker_niceness" not in os.environ  # the caller's environment is left as it was
