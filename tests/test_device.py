"""The device a run used is named (solver/device.py): the CPU model here (conftest started
Taichi on the CPU), a failed driver query names no device and never raises, and the run
folder records it (tests/test_outputs.py checks the log and summary.json of a CPU run;
tests/test_vulkan.py those of a Vulkan run)."""
import numpy as np
import pytest
import taichi as ti

from taichi_fpm.solver import backend, device


def test_the_cpu_backend_names_the_cpu_model_and_threads():
    be = backend.current()
    assert be.device_kind == "cpu" and be.device == device.cpu_model() != ""
    n = ti.lang.impl.current_cfg().cpu_max_num_threads
    assert be.device_detail == f"the CPU, {n} thread{'s' if n != 1 else ''}"
    assert be.describe().startswith(f"taichi arch {be.arch} on {be.device}, the CPU")
    assert be.record() == {"requested": "cpu", "arch": be.arch, "precision": "f64",
                           "device": be.device, "device_kind": "cpu",
                           "device_detail": be.device_detail, "loops": backend.loops()}


def test_loops_are_serial_on_the_cpu_below_the_threshold(monkeypatch):
    """The mode kernels compile in: serial below SERIAL_BELOW particles, parallel above, as
    TAICHI_FPM_LOOPS says where it is set; a bad value names the variable."""
    before = backend.loops()
    try:
        monkeypatch.delenv("TAICHI_FPM_LOOPS", raising=False)
        threads = ti.lang.impl.current_cfg().cpu_max_num_threads
        assert backend.choose_loops(backend.SERIAL_BELOW - 1) == "serial"
        big = backend.choose_loops(backend.SERIAL_BELOW)
        assert big == ("serial" if threads == 1 else "parallel") == backend.loops()
        monkeypatch.setenv("TAICHI_FPM_LOOPS", "parallel")
        assert backend.choose_loops(10) == "parallel"
        monkeypatch.setenv("TAICHI_FPM_LOOPS", "fast")
        with pytest.raises(ValueError, match="TAICHI_FPM_LOOPS='fast'"):
            backend.choose_loops(10)
    finally:
        backend._loops = before


def test_a_serial_kernel_runs_its_loop_serially():
    """The hook puts ti.loop_config(serialize=True) before an outermost loop: a loop whose
    iterations depend on each other gives the serial answer (a running sum)."""
    before = backend.loops()
    backend.choose_loops(10)
    if backend.loops() != "serial":
        pytest.skip("loops forced parallel here")
    a = ti.field(ti.i32, shape=64)

    @ti.kernel
    def running():
        for i in range(1, 64):
            a[i] = a[i - 1] + 1

    try:
        running()
        assert a.to_numpy().tolist() == list(range(64))
    finally:
        backend._loops = before


def _parallel_kernels(build):
    """Kernels that ``build`` defines, compiled with parallel loops on the CPU."""
    before = backend.loops()
    backend._install_loop_hook()
    backend._loops = "parallel"
    try:
        return build()
    finally:
        backend._loops = before


def test_parallel_loops_run_every_index_once_in_interleaved_chunks():
    """An outermost range loop runs as CHUNKS_PER_THREAD chunks a thread, dealt out in turn:
    every index of the range once (empty, short and long ranges, run-time bounds).  How evenly
    the threads share the work is timed in docs/benchmarks.md, not here: the suite's workers
    share the cores."""
    n = 70_000
    hits = ti.field(ti.i32, shape=n)

    def build():
        @ti.kernel
        def visit(lo: ti.i32, hi: ti.i32):
            for i in range(lo, hi):
                hits[i] += 1
        visit(0, 1)
        return visit

    visit = _parallel_kernels(build)
    for lo, hi in ((0, 0), (5, 3), (0, 1), (3, 1000), (0, 5_000), (7, n)):
        hits.fill(0)
        visit(lo, hi)
        h = hits.to_numpy()
        assert (h[lo:hi] == 1).all() and h[:lo].sum() == 0 and h[max(hi, lo):].sum() == 0


def test_parallel_loops_leave_inner_and_serial_loops_in_order():
    """Only outermost loops are split: a loop inside a func called from a parallel loop, and a
    loop marked serial, run in order (running sums)."""
    a = ti.field(ti.i32, shape=(8, 2000))
    b = ti.field(ti.i32, shape=2000)

    def build():
        @ti.func
        def running(r):
            for j in range(1, 2000):
                a[r, j] = a[r, j - 1] + 1

        @ti.kernel
        def rows():
            for r in range(8):
                running(r)

        @ti.kernel
        def serial():
            ti.loop_config(serialize=True)
            for i in range(1, 2000):
                b[i] = b[i - 1] + 1
        rows()
        serial()

    _parallel_kernels(build)
    assert (a.to_numpy() == np.arange(2000)).all() and (b.to_numpy() == np.arange(2000)).all()


def test_the_cpu_model_is_the_one_in_proc_cpuinfo():
    try:
        text = open("/proc/cpuinfo", encoding="utf-8").read()
    except OSError:
        return                                    # not Linux: platform's name is used
    names = [ln.split(":", 1)[1].strip() for ln in text.splitlines()
             if ln.lower().startswith(("model name", "hardware", "cpu model"))]
    if names:
        assert device.cpu_model() == names[0]


def test_a_device_query_that_fails_names_no_device_and_says_why(monkeypatch):
    # no Vulkan driver to be found: the loader's instance fails (or there is no loader)
    monkeypatch.setenv("VK_ICD_FILENAMES", "/nonexistent/icd.json")
    d = device.query("vulkan")
    assert d.kind == "unknown" and d.name == "unknown device"
    assert "no vulkan device" in d.detail and ("ICD" in d.detail or "libvulkan" in d.detail)
    bad = device.query("metal")
    assert bad.kind == "unknown" and "unknown api 'metal'" in bad.detail


def test_a_software_device_says_it_is_not_a_gpu():
    d = device.Device("llvmpipe (LLVM 15.0.6, 256 bits)", "software",
                      "a software Vulkan 1.3 device on the CPU, not a GPU")
    assert d.describe() == ("llvmpipe (LLVM 15.0.6, 256 bits), a software Vulkan 1.3 device "
                            "on the CPU, not a GPU")


def test_taichis_pick_rule_for_vulkan_devices(monkeypatch):
    """The device Taichi 1.7.4 takes: TI_VISIBLE_DEVICE if it is usable, else the first of the
    highest scores (a discrete GPU over lavapipe)."""
    devs = [{"name": "llvmpipe", "type": "CPU", "api": "1.3", "score": 1400},
            {"name": "GPU A", "type": "discrete GPU", "api": "1.3", "score": 2400},
            {"name": "GPU B", "type": "discrete GPU", "api": "1.3", "score": 2400}]
    monkeypatch.delenv("TI_VISIBLE_DEVICE", raising=False)
    assert device.vulkan_pick(devs)["name"] == "GPU A"
    monkeypatch.setenv("TI_VISIBLE_DEVICE", "0")
    assert device.vulkan_pick(devs)["name"] == "llvmpipe"
    monkeypatch.setenv("TI_VISIBLE_DEVICE", "7")           # not a device: the rule again
    assert device.vulkan_pick(devs)["name"] == "GPU A"
