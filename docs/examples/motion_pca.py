"""How well a linear codec reconstructs held-out motions: principal components of the
training motions, in the motion VAE's loss metric (numpy and read_rs).

For k leading components of a training split's camera-frame motions (each pose value
weighed as `read-nets`' VAE loss weighs it: u, v by 10 / 2, depth by 1, each of the six
rotation values by 1 / 6, the grip by 1), prints the per-pose RMS error of the held-out
split's reconstructions: (u, v) in normalised image units, depth in metres, the 6D
rotation. k = 0 is the mean training motion. Compare with `read-cli diagnose`'s "VAE
Dec(Enc(M0))" row of a model (its uv and depth columns are the same measures).

    python3 docs/examples/motion_pca.py DATA/PB/train DATA/PB/validation
"""
import sys

import numpy as np

import read_rs

UV_WEIGHT, DEPTH_WEIGHT = 10.0, 1.0


def motions(path):
    split = read_rs.Dataset(path)
    return np.stack([split[i]["motion"] for i in range(len(split))]).astype(np.float64)


def value_weights():
    w = np.empty(10)
    w[0:2] = UV_WEIGHT / 2
    w[2] = DEPTH_WEIGHT
    w[3:9] = 1 / 6
    w[9] = 1.0
    return np.sqrt(w)


def errors(truth, reconstruction):
    d = reconstruction - truth
    uv = np.sqrt((d[..., 0:2] ** 2).sum(-1).mean())
    depth = np.sqrt((d[..., 2] ** 2).mean())
    rotation = np.sqrt((d[..., 3:9] ** 2).sum(-1).mean())
    return uv, depth, rotation


def main(train_dir, held_out_dir, ks=(0, 1, 2, 3, 4, 6, 8, 12, 16, 32)):
    train, held_out = motions(train_dir), motions(held_out_dir)
    n, s, p = train.shape
    w = value_weights()
    mean = train.mean(0)
    centred = ((train - mean) * w).reshape(n, s * p)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    queries = ((held_out - mean) * w).reshape(len(held_out), s * p)
    print(f"{n} training motions, {len(held_out)} held out, {s} poses")
    print("components  uv rms   depth m  rotation")
    for k in ks:
        basis = vt[:k]
        rec = (queries @ basis.T @ basis).reshape(held_out.shape) / w + mean
        print("%10d  %.4f   %.4f   %.4f" % (k, *errors(held_out, rec)))


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
