# python3 bench/perturb_colmap.py SRC DST DEGREES FRACTION SEED
#
# For measuring camera refinement (`train --camera-lr`) where the poses are known to be off.
# Copies a COLMAP dataset folder (links its images) with each training image's pose perturbed:
# a turn of DEG degrees about a random axis and a shift of FRAC of the camera centres' mean
# distance from their mean, in a random direction. Held-out views (every 8th by name, from the
# first, as `train` holds out) keep their poses.
import struct, sys, os, shutil, math, random
src, dst, deg, frac, seed = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4]), int(sys.argv[5])
rng = random.Random(seed)
def matmul(A, B): return [[sum(A[i][k]*B[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
def tr(A): return [[A[j][i] for j in range(3)] for i in range(3)]
def mv(A, v): return [sum(A[i][k]*v[k] for k in range(3)) for i in range(3)]
def qvec2rot(q):
    w, x, y, z = q
    return [[1-2*y*y-2*z*z, 2*x*y-2*w*z, 2*x*z+2*w*y],
            [2*x*y+2*w*z, 1-2*x*x-2*z*z, 2*y*z-2*w*x],
            [2*x*z-2*w*y, 2*y*z+2*w*x, 1-2*x*x-2*y*y]]
def rot2qvec(R):
    tr_ = R[0][0] + R[1][1] + R[2][2]
    if tr_ > 0:
        s = math.sqrt(tr_ + 1.0) * 2
        q = [0.25 * s, (R[2][1] - R[1][2]) / s, (R[0][2] - R[2][0]) / s, (R[1][0] - R[0][1]) / s]
    elif R[0][0] > R[1][1] and R[0][0] > R[2][2]:
        s = math.sqrt(1.0 + R[0][0] - R[1][1] - R[2][2]) * 2
        q = [(R[2][1] - R[1][2]) / s, 0.25 * s, (R[0][1] + R[1][0]) / s, (R[0][2] + R[2][0]) / s]
    elif R[1][1] > R[2][2]:
        s = math.sqrt(1.0 + R[1][1] - R[0][0] - R[2][2]) * 2
        q = [(R[0][2] - R[2][0]) / s, (R[0][1] + R[1][0]) / s, 0.25 * s, (R[1][2] + R[2][1]) / s]
    else:
        s = math.sqrt(1.0 + R[2][2] - R[0][0] - R[1][1]) * 2
        q = [(R[1][0] - R[0][1]) / s, (R[0][2] + R[2][0]) / s, (R[1][2] + R[2][1]) / s, 0.25 * s]
    return [-v for v in q] if q[0] < 0 else q
def unit():
    v = [rng.gauss(0, 1) for _ in range(3)]
    n = math.sqrt(sum(x*x for x in v)); return [x / n for x in v]
def axis_angle(k, a):
    K = [[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]]
    KK = matmul(K, K)
    return [[(i == j) + math.sin(a) * K[i][j] + (1 - math.cos(a)) * KK[i][j] for j in range(3)] for i in range(3)]
data = open(os.path.join(src, 'sparse/0/images.bin'), 'rb').read()
n = struct.unpack_from('<Q', data, 0)[0]
off = 8
recs = []
for _ in range(n):
    iid, qw, qx, qy, qz, tx, ty, tz, cid = struct.unpack_from('<i7di', data, off)
    p = off + 64
    e = data.index(b'\0', p)
    name = data[p:e].decode()
    npts = struct.unpack_from('<Q', data, e + 1)[0]
    end = e + 1 + 8 + npts * 24
    recs.append([iid, [qw, qx, qy, qz], [tx, ty, tz], cid, name, data[e+1:end]])
    off = end
assert off == len(data)
centres = [[-c for c in mv(tr(qvec2rot(q)), t)] for _, q, t, _, _, _ in recs]
mean = [sum(c[a] for c in centres) / n for a in range(3)]
spread = sum(math.dist(c, mean) for c in centres) / n
held = set(sorted(r[4] for r in recs)[::8])
out = bytearray(struct.pack('<Q', n))
moved = 0
for iid, q, t, cid, name, tail in recs:
    if name not in held:
        R = qvec2rot(q)
        C = [-c for c in mv(tr(R), t)]
        dR = axis_angle(unit(), math.radians(deg))
        d = unit()
        R2 = tr(matmul(dR, tr(R)))
        C2 = [C[a] + frac * spread * d[a] for a in range(3)]
        q, t = rot2qvec(R2), [-v for v in mv(R2, C2)]
        moved += 1
    out += struct.pack('<i7di', iid, *q, *t, cid) + name.encode() + b'\0' + tail
if os.path.exists(dst):
    shutil.rmtree(dst)
os.makedirs(os.path.join(dst, 'sparse/0'))
for f in os.listdir(os.path.join(src, 'sparse/0')):
    if f != 'images.bin':
        shutil.copy(os.path.join(src, 'sparse/0', f), os.path.join(dst, 'sparse/0', f))
open(os.path.join(dst, 'sparse/0/images.bin'), 'wb').write(out)
os.symlink(os.path.abspath(os.path.join(src, 'images')), os.path.join(dst, 'images'))
print(f'{moved} of {n} poses perturbed by {deg} deg and {frac} of the centres\' spread ({spread:.3f}); held out: {sorted(held)}')
