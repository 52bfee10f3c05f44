"""MCAP ingest speed and memory: ROS 2 sensor_msgs/Imu (+ MagneticField) → ImuLog arrays.

    python benchmarks/bench_mcap.py [--messages 1000000] [--generic 100000] [--keep DIR]

Writes ROS 2 bags (zstd chunks of 1 MiB, as rosbag2 / mcap_ros2 write them; payloads from
attlog.io.mcap.ros_cdr.encode_batch, byte-identical to mcap_ros2's encoder) of N Imu messages at
400 Hz plus MagneticField at 1/8 of that, then times, each in a fresh subprocess so that peak
RSS (ru_maxrss) belongs to that run alone:

* read_mcap_log end to end (fast CDR path), on N/4 and N messages: msgs/s and peak RSS, to show
  memory grows with the output arrays (≈ 100 B per sample), not with the file;
* read_mcap_log with the fast path switched off (mcap_ros2's generic decoder) on --generic msgs;
* mcap's NonSeekingReader(validate_crcs=True) iterating the records alone (no decoding), and the
  seeking reader's iter_messages(log_time_order=False) for its peak RSS.

The aim: 150,000 msg/s end to end on a 1e6-message file.

Output (docs/mcap.md, "Writing results as a ROS 2 bag"): `attlog run DUMP -o OUT.mcap --no-plots`
in a fresh process on the paper flight simulated for 15 min and for --output-hours (1 h) at
100 Hz (attlog serial dumps made as benchmarks/bench_memory.py makes them): bytes per IMU sample
of the ROS 2 bag and the run's peak RSS (wait4's ru_maxrss), to show memory flat in the log's
length; --foxglove also measures the Foxglove profile (whole estimate in memory). The aim:
≤ 300 bytes a sample and < 600 MB for the hour.

    python benchmarks/bench_mcap.py --skip-input [--output-hours 1] [--foxglove] [--keep DIR]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

_CHILD = r"""
import json, sys, time
def hwm():  # peak RSS of this process image, MB (VmHWM resets at exec, unlike ru_maxrss)
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
mode, path = sys.argv[1], sys.argv[2]
import numpy, mcap.reader, attlog.io.mcap.reader as mr, attlog.io.mcap.ros_cdr as ros_cdr
base = hwm()
t = time.perf_counter()
if mode in ("fast", "generic"):
    if mode == "generic":
        ros_cdr.fast_layout = lambda *a: None
    log = mr.read_mcap_log(path)
    n = len(log.imu) + (len(log.mag) if log.mag is not None else 0)
elif mode == "nonseeking":
    n = 0
    with open(path, "rb") as fh:
        for _ in mcap.reader.NonSeekingReader(fh, validate_crcs=True).iter_messages(log_time_order=False):
            n += 1
else:
    n = 0
    with open(path, "rb") as fh:
        for _ in mcap.reader.make_reader(fh, validate_crcs=True).iter_messages(log_time_order=False):
            n += 1
dt = time.perf_counter() - t
print(json.dumps({"n": n, "s": dt, "peak_mb": hwm(), "import_mb": base}))
"""


def make_bag(path: Path, n: int, seed: int = 0) -> float:
    """A ROS 2 bag with n Imu messages (400 Hz) and n/8 MagneticField messages; returns seconds."""
    from mcap.writer import CompressionType, Writer

    from attlog.io.mcap import ros_cdr

    t = time.perf_counter()
    rng = np.random.default_rng(seed)
    t0 = 1_700_000_000_000_000_000
    ns = t0 + np.arange(n, dtype=np.int64) * 2_500_000
    m = n // 8
    mns = t0 + 1_250_000 + np.arange(m, dtype=np.int64) * 20_000_000
    cov = np.zeros((n, 9))
    cov[:, 0] = -1.0
    imu = ros_cdr.encode_batch("imu", ns // 10**9, ns % 10**9, "imu_link", {
        "orientation": np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)), "orientation_covariance": cov,
        "angular_velocity": rng.normal(0, 0.3, (n, 3)), "linear_acceleration": rng.normal(0, 0.5, (n, 3)) + [0, 0, 9.81]})
    mag = ros_cdr.encode_batch("mag", mns // 10**9, mns % 10**9, "imu_link", {"magnetic_field": rng.normal(0, 3e-5, (m, 3))})
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=1024 * 1024, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="attlog bench")
        c_imu = w.register_channel("/imu/data", "cdr", w.register_schema(ros_cdr.IMU_SCHEMA, "ros2msg", ros_cdr.IMU_MSGDEF.encode()))
        c_mag = w.register_channel("/imu/mag", "cdr", w.register_schema(ros_cdr.MAG_SCHEMA, "ros2msg", ros_cdr.MAG_MSGDEF.encode()))
        times = ns.tolist()
        mtimes = mns.tolist()
        j = 0
        for i in range(n):
            while j < m and mtimes[j] <= times[i]:
                w.add_message(c_mag, mtimes[j], mag[j].tobytes(), mtimes[j], j)
                j += 1
            w.add_message(c_imu, times[i], imu[i].tobytes(), times[i], i)
        w.finish()
    return time.perf_counter() - t


def child(mode: str, path: Path) -> dict:
    out = subprocess.run([sys.executable, "-c", _CHILD, mode, str(path)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench_output(d: Path, hours: float, foxglove: bool) -> None:
    """bytes/sample and peak RSS of `attlog run DUMP -o X.mcap` (see the module docstring)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_memory import _GEN, _timed

    print(f"\n{'attlog run -> .mcap':<44} {'samples':>9} {'s':>7} {'MB':>8} {'B/sample':>9} {'peak RSS MB':>12}")
    for minutes in (15, int(round(hours * 60))):
        dump = d / f"flight_{minutes}min_100hz.bin"
        if not dump.exists():
            gen = _GEN.replace("duration=3600.0", f"duration={minutes * 60.0}")
            subprocess.run([sys.executable, "-c", gen, str(dump), "1", "100", "20"], check=True)
        for profile in ("ros2", "foxglove") if foxglove else ("ros2",):
            out = d / f"out_{minutes}min_{profile}.mcap"
            wall, rss, _ = _timed([sys.executable, "-m", "attlog", "run", str(dump), "-o", str(out), "--no-plots",
                                   "-q", "--mcap-profile", profile])
            n = int(minutes * 60 * 100)
            size = out.stat().st_size
            print(f"{f'{minutes} min at 100 Hz, profile {profile}':<44} {n:>9} {wall:7.1f} {size / 1e6:8.1f} "
                  f"{size / n:9.0f} {rss:12.0f}", flush=True)
            out.unlink()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--messages", type=int, default=1_000_000, help="Imu messages in the large file")
    ap.add_argument("--generic", type=int, default=100_000, help="Imu messages for the generic-decoder run")
    ap.add_argument("--keep", type=Path, default=None, help="directory to keep the bags in")
    ap.add_argument("--no-seeking", action="store_true", help="skip the seeking-reader memory run")
    ap.add_argument("--skip-input", action="store_true", help="skip the reading runs")
    ap.add_argument("--skip-output", action="store_true", help="skip the `attlog run -> .mcap` runs")
    ap.add_argument("--output-hours", type=float, default=1.0, help="length of the long output run")
    ap.add_argument("--foxglove", action="store_true", help="also measure the Foxglove output profile")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        d = args.keep or Path(tmp)
        d.mkdir(parents=True, exist_ok=True)
        if not args.skip_output:
            bench_output(d, args.output_hours, args.foxglove)
        if args.skip_input:
            return
        sizes = {"large": args.messages, "quarter": args.messages // 4, "generic": args.generic}
        paths = {}
        for name, n in sizes.items():
            paths[name] = d / f"imu_{n}.mcap"
            if not paths[name].exists():
                s = make_bag(paths[name], n)
                print(f"wrote {paths[name].name}: {n} Imu + {n // 8} MagneticField msgs, "
                      f"{paths[name].stat().st_size / 1e6:.1f} MB in {s:.1f} s")
        print(f"{'run':<44} {'msgs':>9} {'s':>7} {'msg/s':>10} {'peak RSS MB':>12} {'(imports)':>10}")

        def show(label: str, r: dict) -> None:
            print(f"{label:<44} {r['n']:>9} {r['s']:7.2f} {r['n'] / r['s']:>10,.0f} {r['peak_mb']:>12.0f} {r['import_mb']:>10.0f}")

        show(f"read_mcap_log fast path, {sizes['quarter']} Imu", child("fast", paths["quarter"]))
        big = child("fast", paths["large"])
        show(f"read_mcap_log fast path, {sizes['large']} Imu", big)
        show(f"read_mcap_log generic (mcap_ros2), {sizes['generic']} Imu", child("generic", paths["generic"]))
        show(f"NonSeekingReader records only, {sizes['large']} Imu", child("nonseeking", paths["large"]))
        if not args.no_seeking:
            show(f"seeking reader records only, {sizes['large']} Imu", child("seeking", paths["large"]))
        rate = big["n"] / big["s"]
        print(f"floor 150,000 msg/s end to end: {'met' if rate >= 150_000 else 'NOT met'} ({rate:,.0f} msg/s)")


if __name__ == "__main__":
    main()
