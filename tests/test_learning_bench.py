"""`adaptgrasp bench sac`: the update-cost benchmark measures every setting it names and refuses bad input."""

import json

import pytest

from adaptgrasp.learning.bench import sac_updates


def test_sac_update_benchmark_measures_each_setting():
    result = sac_updates(repeats=1, updates=2)
    assert set(result["ms_per_update"]) == {"adam_threads2", "fused_adam_threads2", "fused_adam_threads1"}
    assert all(ms > 0 for ms in result["ms_per_update"].values())
    assert result["obs_dim"] == 45 and result["batch_size"] == 256
    shifted = {"snapshot_sac_one_cnn_image_shift4", "snapshot_sac_one_cnn_image_shift4_contiguous",
               "snapshot_sac_one_cnn_image_shift4_group4"}
    assert set(result["visual"]["ms_per_update"]) == {"sb3_sac_separate_cnns", "snapshot_sac_one_cnn"} | shifted
    assert set(result["visual"]["ms_per_update_threads1"]) == shifted
    assert all(ms > 0 for key in ("ms_per_update", "ms_per_update_threads1")
               for ms in result["visual"][key].values())
    # training's heap settings serve each update from memory the process already holds; glibc's defaults fault
    # fresh pages in every update (tens of thousands for the 16 MB snapshot batches)
    default = result["visual_glibc_default_heap"]
    assert default["heap"] == "glibc default"
    assert set(default["ms_per_update"]) == set(result["visual"]["ms_per_update"])
    # summed over the settings: one setting's glibc-default run can fault nothing in a 2-update sample (seen on CI)
    faults, default_faults = result["visual"]["page_faults_per_update"], default["page_faults_per_update"]
    assert sum(faults.values()) < sum(default_faults.values()) / 4
    # each setting that moves whole 16 MB snapshot batches; the grouped arm's batches are a quarter of that, which
    # glibc's defaults mostly serve from the heap too (34 faults per update against 19,000 ungrouped, measured)
    for name in faults.keys() - {"snapshot_sac_one_cnn_image_shift4_group4"}:
        assert faults[name] <= default_faults[name] / 4, name
    with pytest.raises(ValueError, match="repeats"):
        sac_updates(repeats=0)


def test_bench_sac_command_writes_its_json(tmp_path, capsys, monkeypatch):
    """The command's wiring only (the measurement itself is the test above): options reach sac_updates, and the
    JSON it prints and writes carries its result and the command line."""
    from adaptgrasp.cli import main
    from adaptgrasp.learning import bench

    calls = []

    def fake(**kwargs):
        calls.append(kwargs)
        return {"ms_per_update": {"adam_threads2": 9.0}, "updates_per_repeat": kwargs["updates"]}

    monkeypatch.setattr(bench, "sac_updates", fake)
    out = tmp_path / "results" / "sac.json"
    assert main(["bench", "sac", "--repeats", "1", "--updates", "2", "--seed", "7", "--json", "--out", str(out)]) == 0
    assert calls == [{"repeats": 1, "updates": 2, "seed": 7}]
    saved = json.loads(out.read_text())
    assert saved == json.loads(capsys.readouterr().out)
    assert saved["command"].startswith("adaptgrasp bench sac") and saved["ms_per_update"] == {"adam_threads2": 9.0}


def test_machine_description_names_the_cpu_model_and_widest_vector_unit():
    from adaptgrasp.sim.bench import cpu_description, machine

    block = "processor\t: {i}\nmodel name\t: Intel(R) Xeon(R) Processor @ 2.00GHz\ncpu family\t: 6\nmodel\t\t: {m}\n" \
            "stepping\t: 4\nflags\t\t: fpu sse2 avx avx2 {extra}\n\n"
    text = block.format(i=0, m=85, extra="avx512f avx512bw") + block.format(i=1, m=143, extra="amx_tile")
    assert cpu_description(text) == {"cpu": "Intel(R) Xeon(R) Processor @ 2.00GHz",
                                     "cpu_model": "cpu family 6, model 85, stepping 4", "cpu_vector": "avx512f"}
    assert cpu_description(block.format(i=0, m=143, extra="avx512f amx_tile"))["cpu_vector"] == "amx_tile"
    assert cpu_description("processor : 0\nflags : fpu sse2\n")["cpu_vector"] is None
    assert {"cpu", "cpu_model", "cpu_vector", "cores", "python", "mujoco", "platform"} <= set(machine())
