"""`adaptgrasp bench sac`: the update-cost benchmark measures every setting it names and refuses bad input."""

import json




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
