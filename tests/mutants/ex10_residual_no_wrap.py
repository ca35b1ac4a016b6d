"""Mutant of ex10: the bearing residual is not wrapped (off by 2 pi across the +-pi cut)."""
import numpy as np

TARGET = "residual_bearing_is_wrapped"
HINT = "wrap the bearing residual into [-pi, pi)"


def residuals(poses, scans, landmarks, ids):
    poses, landmarks = np.asarray(poses, dtype=float), np.asarray(landmarks, dtype=float)
    if len(ids) != len(scans):
        raise ValueError("one ids array per scan")
    e, r = [], []
    for pose, z, lab in zip(poses, scans, ids):
        z, lab = np.asarray(z, dtype=float).reshape(-1, 2), np.asarray(lab, dtype=int)
        if len(lab) != len(z) or np.any(lab >= len(landmarks)):
            raise ValueError("bad ids")
        for zz, i in zip(z, lab):
            if i < 0:
                continue
            d = landmarks[i] - pose[:2]
            h = np.arctan2(d[1], d[0]) - pose[2]
            e.append([zz[0] - np.hypot(*d), zz[1] - h])
            r.append(zz[0])
    return np.array(e).reshape(-1, 2), np.array(r)
