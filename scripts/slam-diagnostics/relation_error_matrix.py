#!/usr/bin/env python3
"""Mean relation error matrix by (t1 bin, t2 bin): relmat.py trajectory.txt relations bin_s"""
import sys, math, bisect
traj = sorted(tuple(map(float, l.split()[:4])) for l in open(sys.argv[1]) if l.strip() and not l.startswith('#'))
st = [p[0] for p in traj]
def pose(t):
    i = bisect.bisect_left(st, t)
    j = min([k for k in (i-1, i) if 0 <= k < len(traj)], key=lambda k: abs(st[k]-t)); return traj[j]
w = lambda a: math.atan2(math.sin(a), math.cos(a))
t0 = st[0]; b = float(sys.argv[3]); cells = {}
for l in open(sys.argv[2]):
    f = l.split()
    if len(f) < 8: continue
    t1, t2, dx, dy, yaw = float(f[0]), float(f[1]), float(f[2]), float(f[3]), float(f[7])
    p, q = pose(t1), pose(t2); c, s = math.cos(p[3]), math.sin(p[3])
    ex = c*(q[1]-p[1]) + s*(q[2]-p[2]); ey = -s*(q[1]-p[1]) + c*(q[2]-p[2])
    e = math.hypot(ex-dx, ey-dy)
    k = (int((t1-t0)//b), int((t2-t0)//b)); cells.setdefault(k, []).append(e)
n = max(max(k) for k in cells) + 1
print("t1\\t2 " + " ".join(f"{j*b:5.0f}" for j in range(n)))
for i in range(n):
    row = []
    for j in range(n):
        v = cells.get((i, j)); row.append(f"{sum(v)/len(v):5.2f}" if v else "    .")
    print(f"{i*b:5.0f} " + " ".join(row))
