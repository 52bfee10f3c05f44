"""The compiled kernels: one specialisation each, no numba linear algebra (scipy is not a
dependency), and attlog.compiled's view of numba's cache (the notice before a first run, the
filter compiled by a second process)."""
from __future__ import annotations

import inspect
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
KERNEL_MODULES = ("attlog.estimation._ekf_kernel", "attlog.estimation._rts_kernel", "attlog.estimation._wahba_kernel",
                  "attlog.estimation.ekf_model", "attlog.estimation.gyro_integration",
                  "attlog.calibration._timing_kernel", "attlog.io.serial_reader")


def _compiled_sources() -> dict[str, str]:
    """Source of every function numba compiles in the kernel modules."""
    import importlib

    from numba.core.registry import CPUDispatcher

    from attlog.io.serial_reader import _decode_py

    out = {"serial_reader._decode_py": inspect.getsource(_decode_py)}
    for name in KERNEL_MODULES:
        mod = importlib.import_module(name)
        for attr, value in vars(mod).items():
            if isinstance(value, CPUDispatcher):
                out[f"{name}.{attr}"] = inspect.getsource(value.py_func)
    return out


def test_no_kernel_uses_numba_linear_algebra():
    """np.linalg in a compiled function makes numba demand scipy, which attlog does not install."""
    sources = _compiled_sources()
    assert "attlog.estimation._rts_kernel.rts_loop" in sources and len(sources) > 20
    assert [name for name, src in sources.items() if "linalg" in src] == []


def test_the_doors_give_each_kernel_its_one_signature(simulated):
    """Read-only and strided inputs are made the types the kernels were compiled for: a run on
    them adds no specialisation (EKF_LOOP_ARGS, RTS_LOOP_ARGS, INTEGRATE_ARGS)."""
    from attlog.estimation._ekf_kernel import EKF_LOOP_ARGS, ekf_loop
    from attlog.estimation._rts_kernel import RTS_LOOP_ARGS, rts_loop
    from attlog.estimation.config import EkfConfig
    from attlog.estimation.ekf import run_ekf
    from attlog.estimation.gyro_integration import INTEGRATE_ARGS, _integrate, integrate_gyro
    from attlog.estimation.smoother import smooth
    from attlog.types import ImuSamples

    log = simulated("paper-flight", duration=60.0, seed=1).log
    wide = np.concatenate([log.imu.omega_b, log.imu.f_b], axis=1)
    imu = ImuSamples(log.imu.t, wide[:, :3], wide[:, 3:])  # column slices: copied to C order at construction
    for a in (imu.t, imu.omega_b, imu.f_b):
        a.flags.writeable = False
    cfg = EkfConfig()
    run = run_ekf(imu, log.mag, cfg, store_covariance=True)
    smooth(imu, run, cfg)
    integrate_gyro(imu, run.init.x0[:4], run.init.x0[4:7], run.init.x0[7:10])
    assert EKF_LOOP_ARGS in ekf_loop.signatures and RTS_LOOP_ARGS in rts_loop.signatures
    assert INTEGRATE_ARGS in _integrate.signatures
    run_ekf(log.imu, log.mag, cfg)
    integrate_gyro(log.imu, run.init.x0[:4])
    for kernel, args in ((ekf_loop, EKF_LOOP_ARGS), (rts_loop, RTS_LOOP_ARGS), (_integrate, INTEGRATE_ARGS)):
        assert [s for s in kernel.signatures if s != args] == [], kernel.__name__


def test_notice_only_when_a_run_kernel_is_not_cached(monkeypatch, capsys):
    """One stderr line with an estimate when a kernel every run calls must be compiled; none
    when they are cached, none when not announcing (-q)."""
    from attlog import compiled

    missing: list[str] = []
    monkeypatch.setattr(compiled, "uncached", lambda names: [n for n in names if n in missing])
    assert compiled.prepare_kernels(False, background=False) == []
    assert capsys.readouterr().err == ""
    missing[:] = ["rts", "triad"]  # the smoother and a magnetometer kernel: not what a plain run needs
    assert compiled.prepare_kernels(False, background=False) == []
    missing[:] = list(compiled.COMPILE_SECONDS)
    assert compiled.prepare_kernels(True, background=False, announce=False) == missing
    assert capsys.readouterr().err == ""
    compiled.prepare_kernels(True, background=False)
    want = round(sum(compiled.COMPILE_SECONDS.values()))
    assert capsys.readouterr().err == f"attlog: compiling the filter, once: ~{want} s\n"
    compiled.prepare_kernels(False, background=False)
    assert capsys.readouterr().err.count("\n") == 1


def test_wait_for_compiles_what_was_left_then_waits(monkeypatch):
    """At the filter's door: the kernels left for this process are compiled first, then the
    background process is waited for; a table inherited from another process is not waited on."""
    from attlog import compiled

    class Proc:
        waited = False

        def wait(self) -> int:
            Proc.waited = True
            return 0

        def poll(self) -> int:
            return 0

    done: list[str] = []
    monkeypatch.setattr(compiled, "compile_now", done.append)
    monkeypatch.setattr(compiled, "_BACKGROUND", {"ekf": (os.getpid(), Proc())})
    monkeypatch.setattr(compiled, "_WHILE_WAITING", ["rts"])
    compiled.wait_for("rts")  # not the one being compiled elsewhere: nothing to do
    assert done == [] and not Proc.waited
    compiled.wait_for("ekf")
    assert done == ["rts"] and Proc.waited and compiled._BACKGROUND == {}
    monkeypatch.setattr(compiled, "_BACKGROUND", {"ekf": (os.getpid() + 1, Proc())})
    Proc.waited = False
    compiled.wait_for("ekf")
    assert not Proc.waited


def _python(code: str, cache: Path) -> str:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True, text=True,
                         timeout=900)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


@pytest.mark.parametrize("name", ["ekf"])
def test_filter_compiled_by_another_process_is_loaded_from_the_cache(tmp_path, name):
    """`python -m attlog.compiled ekf` leaves in numba's cache exactly what the filter's door
    calls, and its late helpers for the argument types compiled ahead (LATE_HELPER_ARGS):
    afterwards the kernel counts as cached and a run loads it instead of compiling it."""
    cache = tmp_path / "numba-cache"
    check = f"from attlog.compiled import uncached; print(uncached([{name!r}]))"
    assert _python(check, cache) == f"[{name!r}]"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}
    subprocess.run([sys.executable, "-m", "attlog.compiled", name], env=env, cwd=ROOT, check=True, timeout=900)
    assert _python(check, cache) == "[]"
    late = ("from attlog.estimation import _ekf_kernel as k;"
            "print(all(any(key[0] == args for key in getattr(k, n)._cache._cache_file._load_index())"
            " for n, args in k.LATE_HELPER_ARGS.items()))")
    assert _python(late, cache) == "True"  # what the filter compiled is what this process compiles ahead
    run = ("from attlog.simulation import simulate; from attlog.estimation.ekf import run_ekf;"
           "from attlog.estimation._ekf_kernel import ekf_loop; f = simulate('static', duration=5.0).log;"
           "run_ekf(f.imu, f.mag); s = ekf_loop.stats; print(sum(s.cache_hits.values()), sum(s.cache_misses.values()))")
    assert _python(run, cache) == "1 0"
