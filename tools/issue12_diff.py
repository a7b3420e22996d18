#!/usr/bin/env python3
"""Joins two tools/issue12_table.py outputs on (recording, pipeline): before -> after."""
import sys
def load(p):
    rows = {}
    for line in open(p):
        f = line.rstrip("\n").split("\t")
        if f[0] != "recording" and len(f) >= 6:
            rows[(f[0], f[1])] = f[2:6]
    return rows
a, b = load(sys.argv[1]), load(sys.argv[2])
print("recording\tpipeline\tmax_err before->after\tparked\twraps\tmass_err_kg")
for k in b:
    x, y = a.get(k, ["?"] * 4), b[k]
    print("\t".join([k[0], k[1]] + [f"{p}->{q}" if p != q else q for p, q in zip(x, y)]))
