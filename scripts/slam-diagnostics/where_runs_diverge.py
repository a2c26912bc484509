#!/usr/bin/env python3
"""Where two trajectories of the same log part ways: per-scan increment differences.
trajdiff.py good.txt bad.txt [window_scans]"""
import sys, math
def load(p): return [tuple(map(float, l.split()[:4])) for l in open(p) if l.strip() and not l.startswith('#')]
a, b = load(sys.argv[1]), load(sys.argv[2]); w = int(sys.argv[3]) if len(sys.argv) > 3 else 10
wrap = lambda x: math.atan2(math.sin(x), math.cos(x))
def rel(p, q):
    c, s = math.cos(p[3]), math.sin(p[3]); dx, dy = q[1]-p[1], q[2]-p[2]
    return (c*dx+s*dy, -s*dx+c*dy, wrap(q[3]-p[3]))
t0 = a[0][0]; out = []
for i in range(0, len(a)-w):
    ra, rb = rel(a[i], a[i+w]), rel(b[i], b[i+w])
    out.append((abs(wrap(ra[2]-rb[2])), math.hypot(ra[0]-rb[0], ra[1]-rb[1]), i, a[i][0]-t0))
out.sort(reverse=True)
print(f"largest differences over {w} scans: drot_deg dtrans_m scan t_s")
seen = []
for d in out:
    if any(abs(d[2]-s) < 3*w for s in seen): continue
    seen.append(d[2]); print(f"{math.degrees(d[0]):7.2f} {d[1]:.3f} {d[2]:5d} {d[3]:7.2f}")
    if len(seen) >= 12: break
