#!/usr/bin/env python3
"""Issue 12 measurement table: for every recording x pipeline, the max
|v_v estimate - truth| (motor rpm, from the replay summary), the largest
|v_v estimate| after >= 30 s parked (truth |v_v| < 0.05 rpm for 30 s), wrap
events, the mass selection (kf5-rls, kf4-rls) against the true mass, and
what loads the drive: its load and gradients, read from the scenario the
recording carries in its MCAP metadata ("no load": 0 kg on a level road, the
drives the thesis' 70 rpm claim is made for, §6.2.7: "no changes in
dynamics, such as no gradient or mass change").

usage: tools/issue12_table.py [--bin PATH] [--root DIR] [--jobs N] REC.mcap...
Prints one row per recording and pipeline (TSV), then on stderr how many
no-load drives kf5 keeps within 70 rpm, and writes nothing else.
Needs Python with mcap, numpy and zstandard; about a minute for the corpus.
tools/issue12_diff.py BEFORE.tsv AFTER.tsv joins two of its outputs.
"""
import argparse, json, math, os, struct, subprocess, sys, tempfile, tomllib
from concurrent.futures import ThreadPoolExecutor
import numpy as np, zstandard
from mcap.reader import make_reader

PIPES = ["kf5", "kf5-rls", "kf4", "kf6", "kf4-rls"]
N, R = 12.28, 0.21
MPS_TO_RPM = N / R * 30 / math.pi
PARK_S = 30.0


def truth_rpm(rec):
    v = []
    with open(rec, "rb") as f:
        for _, _, m in make_reader(f).iter_messages(topics=["/truth/drivetrain"]):
            v.append(json.loads(m.data)["vehicle_speed_mps"])
    return np.array(v) * MPS_TO_RPM


def drive_load(rec):
    """"no load", or the load and gradients of the recording's scenario."""
    with open(rec, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    text = meta.get("drivebench.scenario", {}).get("toml")
    if text is None:
        return "unknown"  # an imported log: no scenario on record
    sc = tomllib.loads(text)
    grades = sc.get("gradient", [])
    grades = [grades] if isinstance(grades, dict) else grades
    angles = sorted({g["angle_deg"] for g in grades} - {0.0})
    parts = [f"{sc['load_kg']:g} kg"] if sc.get("load_kg", 0.0) > 0.0 else []
    parts += [f"gradients {'/'.join(f'{a:g}' for a in angles)} deg"] if angles else []
    return ", ".join(parts) or "no load"


def trace_column(path, name):
    f = open(path, "rb").read()
    hl = struct.unpack_from("<I", f, 8)[0]
    h = json.loads(f[12:12 + hl])
    off = 12 + hl
    d = zstandard.ZstdDecompressor()
    for fld in h["fields"]:
        n = struct.unpack_from("<I", f, off)[0]
        off += 4
        if fld["name"] == name:
            # a column is a run of zstd frames (pieces of 16384 values)
            raw = d.stream_reader(f[off:off + n], read_across_frames=True).read()
            col = np.frombuffer(raw, dtype="<i4").astype(np.int64)
            return np.cumsum(col).astype(np.int32).astype(np.float64) / (1 << 18)
        off += n
    raise KeyError(name)


def parked_mask(truth):
    """Frames k whose truth (at k+1 ms) has been parked for >= 30 s."""
    still = np.abs(truth) < 0.05
    run = np.zeros(len(truth), dtype=np.int64)
    c = 0
    for i, s in enumerate(still):
        c = c + 1 if s else 0
        run[i] = c
    return run[1:] >= int(PARK_S * 1000)


def one(args, rec, pipe, truth, load, tmp):
    name = os.path.basename(rec)[:-5]
    out = os.path.join(tmp, f"{name}_{pipe}.dbtrace")
    p = subprocess.run([args.bin, "--root", args.root, "-q", "replay", rec, "--pipeline", pipe,
                        "--json", "-o", out], capture_output=True, text=True)
    if p.returncode != 0:
        return [name, pipe, "ERROR " + p.stderr.strip()[:80], "-", "-", "", load]
    s = json.loads(p.stdout)
    acc = s.get("accuracy") or {}
    err = (acc.get("vehicle_error_rpm") or {}).get("max_abs")
    wraps = sum(e["count"] for e in s["events"] if e["event"] == "wrap")
    vv = trace_column(out, "v_v")
    os.remove(out)
    mask = parked_mask(truth)[: len(vv)]
    parked = "-" if not mask.any() else f"{np.abs(vv[: len(mask)][mask]).max():.1f}"
    mass = ""
    if pipe.endswith("-rls") and s.get("mass"):
        m = s["mass"]
        mass = "none" if m["selected_kg"] is None else f"{m['selected_kg'] - m['true_mass_kg']:+.0f}"
    return [name, pipe, f"{err:.1f}" if err is not None else "-", parked, str(wraps), mass, load]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="./target/release/drivebench")
    ap.add_argument("--root", default=".")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("recs", nargs="+")
    args = ap.parse_args()
    print("recording\tpipeline\tmax_err_rpm\tparked_max_rpm\twraps\tmass_err_kg\tload")
    no_load, over = 0, []
    with tempfile.TemporaryDirectory() as tmp, ThreadPoolExecutor(args.jobs) as ex:
        for rec in args.recs:
            truth, load = truth_rpm(rec), drive_load(rec)
            for row in ex.map(lambda p: one(args, rec, p, truth, load, tmp), PIPES):
                print("\t".join(row), flush=True)
                if row[1] == "kf5" and load == "no load":
                    no_load += 1
                    if row[2] == "-" or row[2].startswith("ERROR") or float(row[2]) > 70.0:
                        over.append(f"{row[0]} {row[2]}")
    print(f"kf5 on the no-load drives: {no_load - len(over)} of {no_load} within 70 rpm"
          + (f"; over: {', '.join(over)}" if over else ""), file=sys.stderr)


if __name__ == "__main__":
    main()
