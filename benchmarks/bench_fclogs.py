"""Flight-controller log ingest: MB/s to an ImuLog and peak RSS, each in a fresh process.

* ArduPilot DataFlash: a synthetic log of about --mb MB written here the way the tests' writer
  does (FMT records, then messages: IMU ×3 instances at 400 Hz, MAG at 50 Hz, ATT at 10 Hz,
  BARO at 50 Hz, random float values, so that header-like bytes occur inside payloads as in
  real logs), built with one numpy structured dtype per 40 ms of messages; `read_dataflash_log`
  on the file, and the message walk alone (`scan_dataflash`).
* PX4 ULog: the real logs of ../shared/data/px4-ulog (pyulog), each read --repeat times in one
  process (ULog files cannot be concatenated), MB/s over the bytes read.
* MAVLink tlog (a synthetic one of SCALED_IMU frames, numpy-built with their CRCs) and ROS bags
  (a ROS 1 .bag and a rosbag2 .db3 of sensor_msgs/Imu written with rosbags): read_log.

Peak RSS is the process's ru_maxrss after the read, beside that of the same process after its
imports (the baseline).

    python benchmarks/bench_fclogs.py [--mb 200] [--repeat 20] [--tlog-mb 50] [--bag-messages 100000] [--keep DIR]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
HEAD = b"\xa3\x95"
_CODES = {"b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4", "f": "<f4", "d": "<f8",
          "n": "S4", "N": "S16", "Z": "S64", "c": "<i2", "C": "<u2", "e": "<i4", "E": "<u4", "L": "<i4",
          "M": "u1", "q": "<i8", "Q": "<u8"}
TYPES = {  # name: (type, format, columns)
    "PARM": (64, "QNf", "TimeUS,Name,Value"),
    "IMU": (65, "QBffffffIIfBBHH", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz"),
    "MAG": (66, "QBhhhhhhhhhBI", "TimeUS,I,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOX,MOY,MOZ,Health,S"),
    "ATT": (67, "QccccCCCCB", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF"),
    "BARO": (68, "QBfffcfIffB", "TimeUS,I,Alt,Press,Temp,CRt,SMS,Offset,GndTemp,H,Hx"),
}


def _msg_dtype(name: str) -> np.dtype:
    _, fmt, cols = TYPES[name]
    return np.dtype([("head", "u1", (3,))] + [(c, _CODES[ch]) for c, ch in zip(cols.split(","), fmt)])


def _fmt_record(name: str) -> bytes:
    typ, fmt, cols = TYPES[name]
    length = _msg_dtype(name).itemsize
    return HEAD + bytes([128]) + struct.pack("<BB4s16s64s", typ, length, name.encode(), fmt.encode(), cols.encode())


def write_dataflash(path: Path, mb: float, seed: int = 0) -> int:
    """A synthetic DataFlash log of about `mb` MB; returns the IMU samples of instance 0."""
    rng = np.random.default_rng(seed)
    fmt_fmt = HEAD + bytes([128]) + struct.pack("<BB4s16s64s", 128, 89, b"FMT", b"BBnNZ",
                                                b"Type,Length,Name,Format,Columns")
    head = fmt_fmt + b"".join(_fmt_record(n) for n in TYPES)
    parm = np.zeros(2, _msg_dtype("PARM"))
    parm["head"] = (0xA3, 0x95, TYPES["PARM"][0])
    parm["Name"] = [b"COMPASS_DEC", b"AHRS_ORIENTATION"]
    parm["Value"] = [0.2, 0.0]
    head += parm.tobytes()
    # one block: 16 IMU ticks (2.5 ms) × 3 instances, 2 MAG, 2 BARO; ATT every 4th block
    seq = [("IMU", k, i) for k in range(16) for i in range(3)] + [("MAG", 3, 0), ("MAG", 11, 0),
                                                                    ("BARO", 5, 0), ("BARO", 13, 0)]
    block = np.dtype([(f"m{j}", _msg_dtype(name)) for j, (name, _, _) in enumerate(seq)])
    att = _msg_dtype("ATT")
    per_block = block.itemsize + att.itemsize / 4
    blocks = int(mb * 1e6 / per_block)
    blocks -= blocks % 4
    t0 = 5_000_000 + np.arange(blocks, dtype=np.int64) * 40_000
    arr = np.zeros(blocks, block)
    for j, (name, tick, inst) in enumerate(seq):
        m = arr[f"m{j}"]
        m["head"] = (0xA3, 0x95, TYPES[name][0])
        m["TimeUS"] = t0 + tick * 2500 + inst
        if name == "IMU":
            m["I"] = inst
            for c in ("GyrX", "GyrY", "GyrZ"):
                m[c] = rng.normal(0, 0.01, blocks)
            for c, g in (("AccX", 0.0), ("AccY", 0.0), ("AccZ", -9.80665)):
                m[c] = g + rng.normal(0, 0.05, blocks)
            m["T"] = 40 + rng.normal(0, 0.1, blocks)
        elif name == "MAG":
            m["MagX"], m["MagY"], m["MagZ"] = 180 + rng.integers(-5, 5, blocks), 60, 400
            m["Health"] = 1
        else:
            m["Alt"], m["Press"], m["Temp"] = rng.normal(10, 1, blocks), 101325 + rng.normal(0, 5, blocks), 25.0
    atts = np.zeros(blocks // 4, att)
    atts["head"] = (0xA3, 0x95, TYPES["ATT"][0])
    atts["TimeUS"] = t0[::4] + 100
    atts["Yaw"] = 3000
    with open(path, "wb") as fh:
        fh.write(head)
        raw = arr.view(np.uint8).reshape(blocks // 4, 4 * block.itemsize)
        step = 4096
        for a in range(0, blocks // 4, step):
            b = min(blocks // 4, a + step)
            out = np.empty((b - a, raw.shape[1] + att.itemsize), np.uint8)
            out[:, :raw.shape[1]] = raw[a:b]
            out[:, raw.shape[1]:] = atts[a:b].view(np.uint8).reshape(b - a, att.itemsize)
            fh.write(out.tobytes())
    return blocks * 16


def write_tlog(path: Path, mb: float, seed: int = 0) -> int:
    """A synthetic MAVLink 2 tlog of about `mb` MB: SCALED_IMU records (time stamp, frame with its
    CRC-16/MCRF4XX and CRC_EXTRA 170), built with numpy; returns the frames written."""
    from attlog.io.tlog import crc_x25

    rng = np.random.default_rng(seed)
    frame = np.dtype([("ts", ">u8"), ("stx", "u1"), ("len", "u1"), ("flags", "u1", (2,)), ("seq", "u1"),
                      ("sysid", "u1"), ("compid", "u1"), ("msgid", "u1", (3,)), ("time_boot_ms", "<u4"),
                      ("imu", "<i2", (9,)), ("temperature", "<i2"), ("crc", "<u2")])
    n = int(mb * 1e6 / frame.itemsize)
    rec = np.zeros(n, frame)
    rec["ts"] = 1_700_000_000_000_000 + np.arange(n, dtype=np.uint64) * 20_000
    rec["stx"], rec["len"], rec["sysid"], rec["compid"] = 0xFD, 24, 1, 1
    rec["seq"] = np.arange(n) % 256
    rec["msgid"] = (26, 0, 0)
    rec["time_boot_ms"] = 100_000 + 20 * np.arange(n)
    rec["imu"] = np.round(rng.normal(0, 20, (n, 9)) + [0, 0, -1000, 0, 0, 0, 200, 40, 420])
    rec["temperature"] = 3500
    raw = rec.view(np.uint8).reshape(n, frame.itemsize)
    body = np.concatenate([raw[:, 9:9 + 9 + 24], np.full((n, 1), 170, np.uint8)], axis=1)
    rec["crc"] = crc_x25(body)
    path.write_bytes(rec.tobytes())
    return n


def write_rosbags(d: Path, messages: int) -> list[Path]:
    """A ROS 1 bag and a rosbag2 .db3 of `messages` sensor_msgs/Imu (rosbags' writers)."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    out = []
    for ros1 in (True, False):
        ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        T = ts.types
        Imu, Header, Time = T["sensor_msgs/msg/Imu"], T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
        V3, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
        target = d / ("imu.bag" if ros1 else "imu2")
        with (Writer1(target) if ros1 else Writer2(target, version=9)) as w:
            c = w.add_connection("/imu/data", Imu.__msgtype__, typestore=ts)
            for k in range(messages):
                t = 1_700_000_000_000_000_000 + k * 5_000_000
                stamp = Time(sec=t // 10**9, nanosec=t % 10**9)
                h = Header(seq=k, stamp=stamp, frame_id="imu") if ros1 else Header(stamp=stamp, frame_id="imu")
                m = Imu(header=h, orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=np.zeros(9),
                        angular_velocity=V3(x=0.01, y=0.0, z=0.0), angular_velocity_covariance=np.zeros(9),
                        linear_acceleration=V3(x=0.0, y=0.0, z=9.8), linear_acceleration_covariance=np.zeros(9))
                data = ts.serialize_ros1(m, Imu.__msgtype__) if ros1 else ts.serialize_cdr(m, Imu.__msgtype__)
                w.write(c, t, data)
        out.append(target if ros1 else next(target.glob("*.db3")))
    return out


_CHILD = r"""
import json, resource, sys, time
kind, paths, repeat = sys.argv[1], sys.argv[2].split(","), int(sys.argv[3])
if kind == "ulog":
    from attlog.io.ulog import read_ulog_log as read
elif kind == "any":
    from attlog.io.readers import read_log
    read = lambda p, label: read_log(p)
elif kind == "scan":
    from attlog.io.dataflash import _keep, scan_dataflash
    read = lambda p, label: scan_dataflash(p, _keep(0, 0))
else:
    from attlog.io.dataflash import read_dataflash_log as read
import numpy
def hwm():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
base = hwm()
t = time.perf_counter()
size = 0
samples = 0
import os
for _ in range(repeat):
    for p in paths:
        log = read(p, p)
        size += os.path.getsize(p)
        samples += len(log.imu) if hasattr(log, "imu") else 0
dt = time.perf_counter() - t
print(json.dumps({"seconds": dt, "bytes": size, "samples": samples, "base_rss_kb": base,
                  "peak_rss_kb": hwm()}))
"""


def _child(kind: str, paths: list[str], repeat: int) -> dict:
    out = subprocess.run([sys.executable, "-c", _CHILD, kind, ",".join(paths), str(repeat)], check=True,
                         capture_output=True, text=True, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _line(name: str, r: dict) -> str:
    mb = r["bytes"] / 1e6
    return (f"{name:<34} {mb:8.1f} MB in {r['seconds']:6.2f} s = {mb / r['seconds']:7.1f} MB/s; peak RSS "
            f"{r['peak_rss_kb'] / 1024:6.0f} MB (after imports {r['base_rss_kb'] / 1024:.0f} MB)"
            + (f"; {r['samples']} IMU samples" if r.get("samples") else ""))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mb", type=float, default=200.0)
    ap.add_argument("--repeat", type=int, default=20, help="reads of each ULog sample")
    ap.add_argument("--keep", type=Path, default=None, help="write the DataFlash log here and keep it")
    ap.add_argument("--tlog-mb", type=float, default=50.0, help="size of the synthetic MAVLink tlog")
    ap.add_argument("--bag-messages", type=int, default=100_000, help="IMU messages of each ROS bag")
    args = ap.parse_args()
    print(f"# {platform.node()} {platform.machine()} {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"load {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        d = args.keep or Path(tmp)
        d.mkdir(parents=True, exist_ok=True)
        bin_path = d / "synthetic.bin"
        t = time.perf_counter()
        n = write_dataflash(bin_path, args.mb)
        print(f"# wrote {bin_path.stat().st_size / 1e6:.1f} MB DataFlash ({n} IMU samples per instance) "
              f"in {time.perf_counter() - t:.1f} s")
        print(_line("dataflash: message walk only", _child("scan", [str(bin_path)], 1)))
        print(_line("dataflash: read_dataflash_log", _child("dataflash", [str(bin_path)], 1)))
        tlog = d / "synthetic.tlog"
        n = write_tlog(tlog, args.tlog_mb)
        print(f"# wrote {tlog.stat().st_size / 1e6:.1f} MB MAVLink tlog ({n} SCALED_IMU frames)")
        print(_line("tlog: read_log", _child("any", [str(tlog)], 1)))
        if args.bag_messages:
            for bag in write_rosbags(d, args.bag_messages):
                r = _child("any", [str(bag)], 1)
                print(_line(f"{bag.suffix[1:]}: read_log", r) + f"; {r['samples'] / r['seconds']:.0f} msgs/s")
    ulogs = sorted((ROOT.parent / "shared" / "data" / "px4-ulog").glob("*.ulg"))
    if ulogs:
        print(_line(f"ulog: {len(ulogs)} real files ×{args.repeat}", _child("ulog", [str(p) for p in ulogs],
                                                                          args.repeat)))
    else:
        print("# ulog: no samples in ../shared/data/px4-ulog")


if __name__ == "__main__":
    main()
