"""One numeric path, recorded: one torch thread unless told, and the machine written beside
every result (``run.txt``) and into every new checkpoint."""

import platform

import torch

from minipusht.policies import zoo
from toyexp.plumbing import records

MACHINE_FIELDS = (
    "cpu",
    "cpu_id",
    "cpu_isa",
    "cpu_capability",
    "kernel_isa",
    "torch_threads",
    "python",
    "torch",
    "numpy",
    "pymunk",
)


def test_run_txt_records_the_machine(tmp_path):
    torch.set_num_threads(1)
    path = records.write_run_txt(tmp_path, ["python", "-m", "x"], "seeds 0")
    lines = path.read_text().splitlines()
    assert lines[0] == "python -m x" and lines[2] == "seeds 0"
    fields = dict(line.split(" ", 1) for line in lines[3:])
    assert tuple(fields) == MACHINE_FIELDS
    assert fields["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert fields["torch_threads"] == "1" and fields["torch"] == torch.__version__
    assert fields["python"] == platform.python_version() and fields["cpu"]


def test_a_new_checkpoint_records_the_machine_it_trained_on(tmp_path, monkeypatch):
    from minipusht import data
    from minipusht.policies import training
    from minipusht.policies.chunk import TrainConfig

    monkeypatch.setattr(training, "CACHE_DIR", tmp_path / "cache")
    monkeypatch.setattr(training, "SHIPPED_DIR", tmp_path / "shipped")
    path = tmp_path / "demos.npz"
    data.save(data.collect("deterministic", 1, seed=3, progress=False), path)
    torch.set_num_threads(1)
    config = TrainConfig(objective="regression", hidden=16, depth=1, steps=2, batch_size=16)
    _, meta = training.train(config, path, seed=0, progress=False)
    _, stored = training.load_checkpoint(meta["path"])
    assert tuple(stored["machine"]) == MACHINE_FIELDS
    assert stored["machine"]["torch_threads"] == 1
    assert stored["machine"]["cpu_capability"] == torch.backends.cpu.get_cpu_capability()


def test_commands_run_one_thread_unless_told():
    from minipusht.__main__ import _threads, build_parser

    parser = build_parser()
    for argv in (["train"], ["eval", "--checkpoint", "x.pt"], ["zoo"], ["p1"], ["knn"]):
        assert parser.parse_args(argv).threads == 1, argv
    torch.set_num_threads(2)
    try:
        _threads(parser.parse_args(["train"]))
        assert torch.get_num_threads() == 1
        _threads(parser.parse_args(["train", "--threads", "2"]))
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(1)


def test_a_lone_missing_policy_trains_on_one_thread_like_the_workers(monkeypatch):
    """``zoo.prepare`` trains a single missing entry in this process: on one thread, as its
    workers do, whatever this process runs on; this process's count is restored after."""
    seen = []

    def fake_train(config, dataset, seed, **kwargs):
        seen.append(torch.get_num_threads())
        return None, {"train_seconds": 0.0}

    monkeypatch.setattr(zoo, "train", fake_train)
    monkeypatch.setattr(zoo, "is_cached", lambda e: False)
    torch.set_num_threads(2)
    try:
        zoo.prepare([zoo.entry("regression", 0)], jobs=2, progress=False)
        assert seen == [1] and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(1)


def test_kernel_isa_names_each_library_until_all_three_are_capped(monkeypatch):
    """On an AVX-512 CPU, capping torch's own kernels alone leaves oneDNN and MKL on their
    AVX-512 paths (the committed P1 re-evaluation then differs from an AVX2 machine's in 70 of
    155 numbers); only the three caps of ``AVX2_KERNELS`` together make the record say AVX2."""
    monkeypatch.setattr(records, "native_isa", lambda: "AVX512")
    for variable in records.AVX2_KERNELS:
        monkeypatch.delenv(variable, raising=False)
    monkeypatch.setattr(torch.backends.cpu, "get_cpu_capability", lambda: "AVX2")  # ATen capped
    assert records.kernel_isa() == "torch AVX2, oneDNN AVX512, MKL AVX512"
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "AVX2")
    assert records.kernel_isa() == "torch AVX2, oneDNN AVX2, MKL AVX512"
    monkeypatch.setenv("MKL_ENABLE_INSTRUCTIONS", "AVX2")
    assert records.kernel_isa() == "AVX2"
    # a cap above what the CPU has changes nothing
    monkeypatch.setattr(records, "native_isa", lambda: "AVX2")
    monkeypatch.setenv("MKL_ENABLE_INSTRUCTIONS", "AVX512")
    assert records.kernel_isa() == "AVX2"


def test_a_record_written_before_kernel_isa_reads_its_capability_as_its_kernels(tmp_path):
    path = records.write_run_txt(tmp_path, ["python", "-m", "x"])
    old = [line for line in path.read_text().splitlines() if not line.startswith("kernel_isa")]
    path.write_text("\n".join(old) + "\n")
    read = records.read_machine(path)
    assert read["kernel_isa"] == read["cpu_capability"]


def test_cpu_id_reads_the_first_processors_family_model_and_stepping(tmp_path):
    """Of the first processor, not a later one's; "unknown" without a field or the file."""
    block = "processor\t: {n}\nvendor_id\t: AuthenticAMD\ncpu family\t: {f}\nmodel\t\t: {m}\n"
    block += "model name\t: AMD EPYC\nstepping\t: {s}\n\n"
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text(block.format(n=0, f=25, m=17, s=1) + block.format(n=1, f=23, m=1, s=2))
    assert records.cpu_id(str(cpuinfo)) == "family 25 model 17 stepping 1"
    cpuinfo.write_text("processor\t: 0\ncpu family\t: 23\nmodel\t\t: 1\n\n")  # no stepping
    assert records.cpu_id(str(cpuinfo)) == "unknown"
    assert records.cpu_id(str(tmp_path / "absent")) == "unknown"
