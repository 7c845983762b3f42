"""How densely a training split covers a held-out split's goals (standard library only).

For each held-out episode: the distance (metres) from its goal to the nearest training
goal, where an episode's goal is the expert's world-frame position farthest from the start
(for reach_target the touch, for push_button the press). Prints the median and how many
held-out goals have a training goal within a radius.

    python3 docs/examples/target_density.py DATA/RT/train DATA/RT/validation 0.035
"""
import json, struct, sys, math, array
import os


def shards(d):
    """(shape, values) of `motion_world` in every shard of dataset `d`, in shard order."""
    for name in sorted(n for n in os.listdir(d) if n.endswith('.safetensors')):
        with open(os.path.join(d, name), 'rb') as f:
            n = struct.unpack('<Q', f.read(8))[0]
            header = json.loads(f.read(n))
            v = header['motion_world']
            f.seek(8 + n + v['data_offsets'][0])
            a = array.array('f')
            a.frombytes(f.read(v['data_offsets'][1] - v['data_offsets'][0]))
            yield v['shape'], a


def ends(d):
    res = []
    for shape, a in shards(d):
        res.extend(goals(shape, a))
    return res


def goals(shape, a):
    E, S, P = shape
    res = []
    for e in range(E):
        pts=[a[(e*S+s)*P:(e*S+s)*P+3] for s in range(S)]
        far=max(pts,key=lambda p: math.dist(p,pts[0]))
        res.append(tuple(far))
    return res
train=ends(sys.argv[1]); held=ends(sys.argv[2])
ds=sorted(min(math.dist(h,t) for t in train) for h in held)
within=sum(d<float(sys.argv[3]) for d in ds)
print(f"{len(train)} train, {len(held)} held out: nearest training target median {ds[len(ds)//2]*100:.1f} cm, within {float(sys.argv[3])*100:.1f} cm: {within}/{len(ds)}")
