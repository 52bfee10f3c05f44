"""The numba kernels of `attlog run`: whether numba's on-disk cache holds them, the one line
that says so before a first run compiles them, and the forward filter compiled meanwhile in a
second process.

numba compiles a kernel on its first call and keeps the machine code in its cache (beside the
sources in ``__pycache__``, or in ``NUMBA_CACHE_DIR``); later processes load it in a fraction
of a second. A kernel counts as cached when its cache index holds an entry for its current
source (numba's stamp of the file), its bytecode and this CPU: what numba itself checks
before it loads one (``numba.core.caching``).

On a cold cache the forward filter, the largest kernel, is compiled by a Python process of its
own (``python -m attlog.compiled ekf``) while this one compiles the helpers that process types
last (it finds them in the cache), reads the log and compiles the small kernels it needs
first, then, at the filter's door (``ekf.run_kernel``), those it needs next (the gyro-only
attitude, the smoother), and waits for that process: the filter is then loaded from the
cache. Whatever happens to that process, the result is the same: when it left nothing
in the cache, the filter is compiled here as it would have been.
"""
from __future__ import annotations

import atexit
import os
import subprocess
import sys
from typing import Any, Callable, TextIO

#: Seconds each kernel adds to a first `attlog run` on a 2-core x86_64 machine (numba 0.68;
#: measured with benchmarks/bench_startup.py: the first one compiled in a process also pays
#: numba's own start, counted with the serial scanner).
COMPILE_SECONDS = {
    "ekf": 23.0,  # the forward filter, with its helpers
    "rts": 12.0,  # the smoother's backward pass
    "serial": 3.0,  # the serial-dump frame scanner
    "delay": 0.8,  # the magnetometer-delay search
    "triad": 1.2,  # the accel+mag attitudes
    "gyro": 0.9,  # the gyro-only attitude
    "basis": 0.3,  # the measurement basis of the initialisation
}
#: Start-up of a process that compiles a kernel (interpreter, numpy, numba).
SPAWN_SECONDS = 0.7
#: Of the filter's seconds, those of the helpers compiled here instead (compile_late_helpers).
LATE_HELPER_SECONDS = 1.2
#: The kernel compiled by a process of its own on a cold cache (the filter): the longest, needed
#: only after the log is read and its small kernels are compiled here. (A second process for
#: the smoother was slower on two cores than compiling it here while the filter's door waits.)
BACKGROUND = ("ekf",)
#: The kernels compiled here while the filter's door waits for its process, in this order: the
#: gyro-only attitude (needed right after), the smoother (with --smooth).
WHILE_WAITING = ("gyro", "rts")

#: Processes compiling a kernel for this one, by kernel name, with the pid of the process that
#: started them (a forked worker inherits the table but not the children).
_BACKGROUND: dict[str, tuple[int, subprocess.Popen[bytes]]] = {}
#: Kernels this process compiles while it waits for the background one (see wait_for).
_WHILE_WAITING: list[str] = []


# Each kernel's module, and numba (seconds on a cold start) with it, is imported only when that
# kernel is asked for: the CLI imports this module before it knows which kernels a run needs.
def _ekf() -> tuple[Any, tuple[Any, ...]]:
    from .estimation._ekf_kernel import EKF_LOOP_ARGS, ekf_loop
    return ekf_loop, EKF_LOOP_ARGS


def _rts() -> tuple[Any, tuple[Any, ...]]:
    from .estimation._rts_kernel import RTS_LOOP_ARGS, rts_loop
    return rts_loop, RTS_LOOP_ARGS


def _serial() -> tuple[Any, None]:
    from .io.serial_reader import _kernel
    return _kernel(), None


def _delay() -> tuple[Any, None]:
    from .calibration._timing_kernel import residual_sums
    return residual_sums, None


def _triad() -> tuple[Any, None]:
    from .estimation._wahba_kernel import triad_rows
    return triad_rows, None


def _gyro() -> tuple[Any, tuple[Any, ...]]:
    from .estimation.gyro_integration import INTEGRATE_ARGS, _integrate
    return _integrate, INTEGRATE_ARGS


def _basis() -> tuple[Any, None]:
    from .estimation.ekf_model import measurement_basis
    return measurement_basis, None


#: Each kernel: its numba dispatcher and, for those compiled ahead of their first call, the
#: argument types their door gives them (importing one imports numba and the kernel).
KERNELS: dict[str, Callable[[], tuple[Any, tuple[Any, ...] | None]]] = {
    "ekf": _ekf, "rts": _rts, "serial": _serial, "delay": _delay, "triad": _triad, "gyro": _gyro, "basis": _basis}


def is_cached(dispatcher: Any) -> bool:
    """True when numba's cache index of `dispatcher` (cache=True) holds a version compiled from
    its current source for this CPU (numba.core.caching: the index is dropped when the file's
    stamp changes; each entry is keyed by signature, CPU and bytecode hash)."""
    cache = dispatcher._cache
    wanted = cache._index_key(None, dispatcher.targetctx.codegen())[1:]
    return any(key[1:] == wanted for key in cache._cache_file._load_index())


def uncached(names: list[str]) -> list[str]:
    """The kernels among `names` that numba would compile now (not in its cache); [] when that
    cannot be told (an unexpected numba), so that nothing is announced or started wrongly."""
    try:
        return [name for name in names if not is_cached(KERNELS[name]()[0])]
    except Exception:  # noqa: BLE001 - numba's cache layout is internal: never fail a run on it
        return []


def run_kernels(smooth: bool) -> list[str]:
    """The kernels every `attlog run` calls (the forward filter, the gyro-only attitude, the
    initialisation's basis; the smoother with --smooth): those that decide the notice."""
    return ["ekf", "gyro", "basis"] + (["rts"] if smooth else [])


def expected_seconds(missing: list[str], background: list[str]) -> float:
    """Wall time the compilation of `missing` adds to a run: the kernels compiled here one after
    the other, those in `background` by processes of their own, all sharing the machine's cores."""
    late = LATE_HELPER_SECONDS if "ekf" in background else 0.0
    here = late + sum(COMPILE_SECONDS[name] for name in missing if name not in background)
    away = [SPAWN_SECONDS + COMPILE_SECONDS[name] - (late if name == "ekf" else 0.0) for name in background]
    cores = max(1, min(len(away) + 1, os.cpu_count() or 1))
    return max([here, *away, (here + sum(away)) / cores])


def prepare_kernels(smooth: bool, *, announce: bool = True, background: bool = True,
                    stream: TextIO | None = None) -> list[str]:
    """Before `attlog run`: which of its kernels numba must compile. When one it always calls is
    not cached, start compiling the filter in a process of its own (background), unless told
    not to (announce: not under -q) write one line on stderr with the time to expect, then
    compile the filter's late helpers here; returns the kernels to compile ([] with a warm
    cache)."""
    _WHILE_WAITING.clear()
    if not uncached(run_kernels(smooth)):
        return []
    missing = uncached([name for name in COMPILE_SECONDS if name != "rts" or smooth])
    started = [name for name in BACKGROUND if background and name in missing and compile_in_background(name)]
    if announce:
        seconds = expected_seconds(missing, started)
        print(f"attlog: compiling the filter, once: ~{max(1, round(seconds))} s", file=stream or sys.stderr,
              flush=True)
    if started:
        _WHILE_WAITING.extend(name for name in WHILE_WAITING if name in missing)
        compile_late_helpers()
    return missing


def compile_in_background(name: str) -> bool:
    """Start `python -m attlog.compiled NAME`, which compiles that kernel into numba's cache
    (the same environment, so the same cache); False when it cannot be started."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # this attlog, whatever sys.path says
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)}
    try:
        proc = subprocess.Popen([sys.executable, "-m", "attlog.compiled", name], stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    except OSError:
        return False
    _BACKGROUND[name] = (os.getpid(), proc)
    if len(_BACKGROUND) == 1:
        atexit.register(_stop_background)
    return True


def compile_late_helpers() -> None:
    """The filter's helpers it types last, compiled here into the cache, the last first, while
    the other process types the filter from its start: it finds them there when it gets to them."""
    from .estimation import _ekf_kernel  # numba: as the kernels above

    for name, args in _ekf_kernel.LATE_HELPER_ARGS.items():
        getattr(_ekf_kernel, name).compile(args)


def compile_now(name: str) -> None:
    """Compile kernel `name` (ekf or rts) for the argument types its door gives it, or load it
    from the cache; the other kernels are compiled on their first call."""
    dispatcher, args = KERNELS[name]()
    if args is None:
        raise ValueError(f"{name} has no argument types to be compiled ahead with")
    dispatcher.compile(args)


def wait_for(name: str) -> None:
    """At a kernel's door: when another process is compiling it for this one, compile here
    meanwhile what was left for this process (WHILE_WAITING) and wait for that process, so that
    the call loads the kernel from the cache. Nothing to do otherwise."""
    while _WHILE_WAITING and name in _BACKGROUND:
        compile_now(_WHILE_WAITING.pop(0))
    owner, proc = _BACKGROUND.pop(name, (None, None))
    if proc is not None and owner == os.getpid():
        proc.wait()


def _stop_background() -> None:
    """At exit: stop the compiling processes this run did not wait for (it failed early)."""
    for owner, proc in _BACKGROUND.values():
        if owner == os.getpid() and proc.poll() is None:
            proc.terminate()
            proc.wait()


def main(argv: list[str]) -> int:
    """`python -m attlog.compiled NAME...`: compile those kernels into numba's cache."""
    for name in argv:
        compile_now(name)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
