#!/usr/bin/env python3
"""Relation errors by time: python3 relerr.py trajectory.txt relations [bin_s]"""
import sys, math, bisect
traj = []
for line in open(sys.argv[1]):
    if line.startswith('#') or not line.strip(): continue
    s, x, y, t = map(float, line.split()[:4]); traj.append((s, x, y, t))
traj.sort()
stamps = [p[0] for p in traj]
def pose(t):
    i = bisect.bisect_left(stamps, t)
    best = min([j for j in (i-1, i) if 0 <= j < len(traj)], key=lambda j: abs(stamps[j]-t))
    return traj[best]
def wrap(a): return math.atan2(math.sin(a), math.cos(a))
t0 = stamps[0]; bin_s = float(sys.argv[3]) if len(sys.argv) > 3 else 50
short = {}; longe = []
for line in open(sys.argv[2]):
    f = line.split()
    if len(f) < 8: continue
    t1, t2, dx, dy, yaw = float(f[0]), float(f[1]), float(f[2]), float(f[3]), float(f[7])
    a, b = pose(t1), pose(t2)
    c, s = math.cos(a[3]), math.sin(a[3])
    ex = c*(b[1]-a[1]) + s*(b[2]-a[2]); ey = -s*(b[1]-a[1]) + c*(b[2]-a[2])
    et = wrap(b[3]-a[3])
    e = math.hypot(ex-dx, ey-dy); r = abs(wrap(et-yaw))
    k = int((t1-t0)//bin_s)
    if t2 - t1 <= 5: short.setdefault(k, []).append((e, r))
    else: longe.append((t1-t0, t2-t0, e, r))
print("short relations (dt<=5s) by t1 bin: bin_start n mean_e max_e max_rot_deg")
for k in sorted(short):
    v = short[k]; print(f"{k*bin_s:7.0f} {len(v):4d} {sum(e for e,_ in v)/len(v):.4f} {max(e for e,_ in v):.3f} {math.degrees(max(r for _,r in v)):.2f}")
longe.sort(key=lambda x: -x[2])
print("worst long relations: t1 t2 err rot_deg")
for l in longe[:15]: print(f"{l[0]:7.1f} {l[1]:7.1f} {l[2]:.3f} {math.degrees(l[3]):.2f}")
