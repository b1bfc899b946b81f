"""Motion-generation metrics on recognizer features (the ACTOR / ActFormer protocol).

FID (Frechet distance of Gaussians fitted to features), recognition accuracy (mean per-class
recall), diversity (mean distance of random pairs), multimodality (mean distance of same-class
pairs), and the 95% interval over repeats, all in plain numpy.
"""
import numpy as np


def gaussian_stats(features):
    """Mean and (unbiased) covariance of features (N, D), float64."""
    x = np.asarray(features, np.float64)
    if len(x) < 2:
        raise ValueError(f"need at least 2 feature vectors for a covariance, got {len(x)}")
    return x.mean(axis=0), np.cov(x, rowvar=False)


def _sqrt_psd(a):
    w, v = np.linalg.eigh((a + a.T) / 2)
    return (v * np.sqrt(np.clip(w, 0, None))) @ v.T


def fid_from_stats(mu1, sigma1, mu2, sigma2):
    """|mu1 - mu2|^2 + tr(S1 + S2 - 2 (S1 S2)^(1/2)).

    tr (S1 S2)^(1/2) = sum sqrt(eig(S1^(1/2) S2 S1^(1/2))): the inner matrix is symmetric PSD, so
    eigh is exact and real where scipy's sqrtm of the non-symmetric product can go complex."""
    mu1, mu2 = np.asarray(mu1, np.float64), np.asarray(mu2, np.float64)
    s1, s2 = np.atleast_2d(sigma1).astype(np.float64), np.atleast_2d(sigma2).astype(np.float64)
    r = _sqrt_psd(s1)
    inner = r @ s2 @ r
    tr_covmean = np.sqrt(np.clip(np.linalg.eigvalsh((inner + inner.T) / 2), 0, None)).sum()
    diff = mu1 - mu2
    return float(max(diff @ diff + np.trace(s1) + np.trace(s2) - 2 * tr_covmean, 0.0))


def fid(features_a, features_b):
    return fid_from_stats(*gaussian_stats(features_a), *gaussian_stats(features_b))


def per_class_recall(pred, labels, num_classes):
    """(num_classes,) recall of each class; nan where a class has no samples."""
    pred, labels = np.asarray(pred), np.asarray(labels)
    out = np.full(num_classes, np.nan)
    for c in range(num_classes):
        m = labels == c
        if m.any():
            out[c] = np.mean(pred[m] == c)
    return out


def accuracy(pred, labels, num_classes):
    """Mean per-class recall over the classes present (balanced accuracy)."""
    return float(np.nanmean(per_class_recall(pred, labels, num_classes)))


def _pairs(n, count, rng):
    """`count` index pairs (i, j), i != j, uniform over ordered pairs. ACTOR also allows i == j,
    which adds zero distances and biases both metrics down by about 1/n."""
    i = rng.integers(0, n, count)
    j = (i + rng.integers(1, n, count)) % n
    return i, j


def diversity(features, rng, pairs=200):
    """Mean L2 distance between `pairs` random pairs of samples."""
    x = np.asarray(features, np.float64)
    if len(x) < 2:
        return float("nan")
    i, j = _pairs(len(x), pairs, rng)
    return float(np.linalg.norm(x[i] - x[j], axis=1).mean())


def multimodality(features, labels, rng, pairs_per_class=20):
    """Mean L2 distance between `pairs_per_class` random same-class pairs, averaged over the
    classes with at least two samples."""
    x, labels = np.asarray(features, np.float64), np.asarray(labels)
    dists = []
    for c in np.unique(labels):
        idx = np.flatnonzero(labels == c)
        if len(idx) < 2:
            continue
        i, j = _pairs(len(idx), pairs_per_class, rng)
        dists.append(np.linalg.norm(x[idx[i]] - x[idx[j]], axis=1).mean())
    return float(np.mean(dists)) if dists else float("nan")


def mean_ci(values, z=1.96):
    """(mean, half-width of the 95% interval) over repeats, as ACTOR reports it:
    1.96 * std / sqrt(n), std with ddof = 0."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return float("nan"), float("nan")
    return float(v.mean()), float(z * v.std() / np.sqrt(len(v)))


# ---------------------------------------------------------------------------------------------
# Motion statistics: read off the joints themselves (metres, seconds), no recognizer. The
# features above cannot see how much a figure moves in absolute terms, how steady its root is, or
# where the persons stand relative to each other; these can, and a generator should match real
# data on each.

def partner_distances(joints):
    """joints (N, P >= 2, T, 25, 3) -> (N,): per clip, the mean horizontal distance between the
    roots of persons 1 and 2 (m)."""
    ground = np.asarray(joints, np.float64)[:, :2, :, 0][..., [0, 2]]
    return np.linalg.norm(ground[:, 0] - ground[:, 1], axis=-1).mean(1)


def facing_directions(joints):
    """joints (..., 25, 3), y up -> (..., 2): the unit horizontal (x, z) direction the body faces,
    perpendicular to its left-to-right line across shoulders and hips (NTU joints 4/8, 12/16).
    Right-handed: facing +z, the right side is at -x (on the real takes this is where the feet
    point, 99.6 % of cmu-2p frames)."""
    j = np.asarray(joints, np.float64)
    across = (j[..., 8, :] - j[..., 4, :] + j[..., 16, :] - j[..., 12, :])[..., [0, 2]]
    forward = np.stack([across[..., 1], -across[..., 0]], -1)
    return forward / np.maximum(np.linalg.norm(forward, axis=-1, keepdims=True), 1e-9)


def partner_facing(joints):
    """joints (N, P >= 2, T, 25, 3) -> (N,): per clip, how squarely persons 1 and 2 face each
    other: the cosine between each one's facing direction and the direction to the partner's
    root, averaged over both and the frames (1: face to face; 0: side on; -1: turned away)."""
    j = np.asarray(joints, np.float64)[:, :2]
    ground = j[:, :, :, 0][..., [0, 2]]
    to_partner = ground[:, ::-1] - ground
    to_partner /= np.maximum(np.linalg.norm(to_partner, axis=-1, keepdims=True), 1e-9)
    return (facing_directions(j) * to_partner).sum(-1).mean(axis=(1, 2))


def motion_statistics(joints, fps):
    """joints (N, P, T, 25, 3) in metres -> mean over samples, persons and frames of
      joint_speed       speed of the joints relative to their own root (m/s): how much the body moves
      root_speed        horizontal speed of the root (m/s): travel
      root_jitter       magnitude of the root's acceleration (m/s^2): shaking from frame to frame
      partner_distance  horizontal distance between the roots of persons 1 and 2 (m; P > 1 only)
      partner_facing    how squarely they face each other (partner_facing: 1 face to face; P > 1)"""
    j = np.asarray(joints, np.float64)
    if j.ndim != 5 or j.shape[-2:] != (25, 3) or j.shape[2] < 3:
        raise ValueError(f"joints must be (N, P, T >= 3, 25, 3), got {j.shape}")
    root = j[:, :, :, :1]
    local = j - root
    ground = root[:, :, :, 0][..., [0, 2]]  # (N, P, T, 2): x, z
    out = {
        "joint_speed": float(np.linalg.norm(np.diff(local, axis=2), axis=-1).mean() * fps),
        "root_speed": float(np.linalg.norm(np.diff(ground, axis=2), axis=-1).mean() * fps),
        "root_jitter": float(np.linalg.norm(np.diff(root[..., 0, :], n=2, axis=2), axis=-1).mean() * fps * fps),
    }
    if j.shape[1] > 1:
        out["partner_distance"] = float(partner_distances(j).mean())  # clips share T: the mean over all frames
        out["partner_facing"] = float(partner_facing(j).mean())
    return out


def edge_steps(joints, edge=3):
    """joints (N, P, T, 25, 3) -> (ends, middle): the largest joint jump of each frame step (max
    over joints and persons, m per frame) in the first and last `edge` steps of every clip, and in
    the steps between."""
    j = np.asarray(joints, np.float64)
    if j.ndim != 5 or j.shape[2] < 2 * edge + 3:
        raise ValueError(f"joints must be (N, P, T > {2 * edge + 2}, 25, 3), got {j.shape}")
    steps = np.linalg.norm(np.diff(j, axis=2), axis=-1).max(axis=(1, 3))  # (N, T-1)
    return np.concatenate([steps[:, :edge], steps[:, -edge:]], axis=1), steps[:, edge:-edge]


def edge_step_ratio(joints, edge=3):
    """95th percentile of the per-frame jumps at the clip ends / the same in the middles. Real
    motion has no edge (about 1.0); a generator whose discriminator never judged the clip ends
    jumps there, and the figure pops when the clip loops."""
    ends, middle = edge_steps(joints, edge)
    return float(np.percentile(ends, 95) / max(np.percentile(middle, 95), 1e-9))


def edge_worst_ratio(joints, edge=3):
    """The worst per-frame jump at the clip ends / the 95th percentile in the middles. A maximum:
    it grows with the number of clips (real windows: 1.3-3 over 128 clips), so read it only
    against real windows of the same count."""
    ends, middle = edge_steps(joints, edge)
    return float(ends.max() / max(np.percentile(middle, 95), 1e-9))


def edge_jump_share(joints, limit=1.5, edge=3):
    """The share of clips whose worst jump at the ends exceeds `limit` x the 95th percentile of
    that clip's own middle: issue 11's statistic read clip by clip. A share, so unlike the worst
    jump over all clips it does not grow with their number, and a fast clip (a dash) is held to
    its own middle, not to a slow clip's. Real windows: 0-5 % (bandai-1p and cmu-2p, 8 draws of 128)."""
    ends, middle = edge_steps(joints, edge)  # per clip: (N, 2 * edge), (N, T - 1 - 2 * edge)
    return float(np.mean(ends.max(axis=1) > limit * np.maximum(np.percentile(middle, 95, axis=1), 1e-9)))
