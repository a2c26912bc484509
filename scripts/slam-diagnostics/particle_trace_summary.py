#!/usr/bin/env python3
"""Per-node particle match summary from a TRACE log: particle_trace_summary.py LOG FIRST LAST"""
import re, sys, collections
d = collections.defaultdict(list)
for l in open(sys.argv[1]):
    if 'particle matched' not in l: continue
    l = re.sub(r'\x1b\[[0-9;]*m', '', l)
    kv = dict(re.findall(r'(\w+)=(-?[\d.e+-]+)', l))
    d[int(kv['node'])].append((float(kv['mode_theta_rad'])-float(kv['predicted_theta_rad']), float(kv['dx_m']), float(kv['dy_m']), float(kv['score']), float(kv['correlative_score']), float(kv['ll'])))
lo, hi = int(sys.argv[2]), int(sys.argv[3])
for n in sorted(d):
    if lo <= n <= hi:
        v = d[n]
        dt = [x[0] for x in v]; sc = [x[3] for x in v]; ll=[x[5] for x in v]
        print(f"{n:4d} n={len(v):2d} dtheta {min(dt):+.3f}..{max(dt):+.3f} dxy {v[0][1]:+.3f},{v[0][2]:+.3f} score {min(sc):.2f}..{max(sc):.2f} corr {v[0][4]:.2f} ll {min(ll):.0f}..{max(ll):.0f}")
