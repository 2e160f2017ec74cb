"""How well the detector's scores separate divers from everything else.

``RegionSampler`` collects, frame by frame, the detector's per-place maps
(``SpectraResult.maps``: cue name -> 2-D array over the source image, "score" = the final
decision score): places whose centre lies inside a ground-truth box are positives, places
outside every box (all places of a frame without a diver) negatives; and per frame, the
frame's largest final score against whether the frame has a diver (the acquisition
decision). ``auc``, ``roc_curve`` and ``threshold_at_fpr`` are the ROC math for the rule
``score >= t``; ``separation`` tabulates them, ``plot_separation`` draws them.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

PLACE_FPRS = (1e-2, 1e-3, 1e-4)
FRAME_FPRS = (1e-1, 1e-2, 1e-3)


class RegionSampler:
    """Map values at diver places (positives) and elsewhere (negatives), per map key, and
    each frame's largest final score with whether the frame has a diver."""

    def __init__(self):
        self.pos: dict[str, list] = {}
        self.neg: dict[str, list] = {}
        self.frame_max: list[float] = []
        self.frame_diver: list[bool] = []

    def add(self, maps: dict, boxes, image_size) -> None:
        """One frame: ``maps`` as in ``SpectraResult.maps``, ``boxes`` [(x, y, w, h)] in
        source px, ``image_size`` (W, H)."""
        w, h = image_size
        inside = None
        for key, m in maps.items():
            m = np.asarray(m, np.float32)
            if inside is None or inside.shape != m.shape:
                inside = box_mask(boxes, m.shape, (w, h))
            ok = np.isfinite(m)
            self.pos.setdefault(key, []).append(m[inside & ok])
            self.neg.setdefault(key, []).append(m[~inside & ok])
            if key == "score":
                self.frame_max.append(float(m[ok].max()) if ok.any() else -math.inf)
                self.frame_diver.append(bool(len(boxes)))

    def values(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        return _cat(self.pos.get(key, [])), _cat(self.neg.get(key, []))

    def frames(self) -> tuple[np.ndarray, np.ndarray]:
        s = np.asarray(self.frame_max, np.float64)
        d = np.asarray(self.frame_diver, bool)
        return s[d], s[~d]

    def keys(self) -> list[str]:
        return sorted(self.pos, key=lambda k: (k != "score", k))

    @staticmethod
    def merged(samplers) -> "RegionSampler":
        out = RegionSampler()
        for s in samplers:
            for k in s.pos:
                out.pos.setdefault(k, []).extend(s.pos[k])
                out.neg.setdefault(k, []).extend(s.neg[k])
            out.frame_max += s.frame_max
            out.frame_diver += s.frame_diver
        return out


def _cat(parts) -> np.ndarray:
    return np.concatenate(parts) if parts else np.zeros(0, np.float32)


def box_mask(boxes, shape, image_size) -> np.ndarray:
    """(map_h, map_w) bool: the map places whose source position ((j+0.5) W/map_w,
    (i+0.5) H/map_h) lies inside any of ``boxes`` [(x, y, w, h)]."""
    mh, mw = shape
    w, h = image_size
    xs = (np.arange(mw) + 0.5) * (w / mw)
    ys = (np.arange(mh) + 0.5) * (h / mh)
    out = np.zeros((mh, mw), bool)
    for bx, by, bw, bh in boxes:
        out |= np.outer((ys >= by) & (ys <= by + bh), (xs >= bx) & (xs <= bx + bw))
    return out


def auc(pos, neg) -> float | None:
    """Area under the ROC curve = P(a positive scores above a negative), ties counting
    half (Mann-Whitney U / (n_pos n_neg)); None without both kinds of sample."""
    pos = np.asarray(pos, np.float64)
    neg = np.asarray(neg, np.float64)
    pos, neg = pos[~np.isnan(pos)], neg[~np.isnan(neg)]
    if pos.size == 0 or neg.size == 0:
        return None
    x = np.concatenate([pos, neg])
    order = np.argsort(x, kind="stable")
    xs = x[order]
    starts = np.flatnonzero(np.r_[True, xs[1:] != xs[:-1]])
    counts = np.diff(np.r_[starts, xs.size])
    avg = starts + (counts + 1) / 2.0                     # 1-based mean rank of each tie run
    ranks = np.empty(x.size)
    ranks[order] = np.repeat(avg, counts)
    u = ranks[:pos.size].sum() - pos.size * (pos.size + 1) / 2.0
    return float(u / (pos.size * neg.size))


def roc_curve(pos, neg, points: int = 512) -> tuple[np.ndarray, np.ndarray]:
    """(fpr, tpr) of the rule ``score >= t`` for ``points`` thresholds spread over the
    quantiles of all samples, from (0, 0) to (1, 1)."""
    pos = np.sort(np.asarray(pos, np.float64))
    neg = np.sort(np.asarray(neg, np.float64))
    allv = np.concatenate([pos, neg])
    t = np.unique(np.quantile(allv, np.linspace(0.0, 1.0, points)))[::-1]
    tpr = (pos.size - np.searchsorted(pos, t, "left")) / max(pos.size, 1)
    fpr = (neg.size - np.searchsorted(neg, t, "left")) / max(neg.size, 1)
    return np.r_[0.0, fpr, 1.0], np.r_[0.0, tpr, 1.0]


def threshold_at_fpr(pos, neg, fpr: float) -> dict:
    """The lowest threshold t whose rule ``score >= t`` passes at most a fraction ``fpr``
    of the negatives, with its rates; ``resolved`` is False when ``fpr`` is below one
    negative (the threshold then is just above the largest negative)."""
    neg = np.sort(np.asarray(neg, np.float64))[::-1]
    pos = np.asarray(pos, np.float64)
    n = neg.size
    if n == 0:
        return {"fpr_target": fpr, "threshold": None, "tpr": None, "fpr": None,
                "resolved": False, "n_neg": 0}
    k = int(math.floor(fpr * n + 1e-9))
    t = float(np.nextafter(neg[min(k, n - 1)], np.inf)) if k < n else float(neg[-1])
    return {"fpr_target": fpr, "threshold": t,
            "tpr": float((pos >= t).mean()) if pos.size else None,
            "fpr": float((neg >= t).mean()), "resolved": k >= 1, "n_neg": int(n)}


def separation(samplers: dict) -> dict:
    """AUCs per map key (per place) and of the frame maximum (per frame), for each named
    sampler and all together; thresholds of the final score at ``PLACE_FPRS`` (per place)
    and ``FRAME_FPRS`` (per frame)."""
    groups = dict(samplers)
    groups["all"] = RegionSampler.merged(samplers.values())
    keys = groups["all"].keys()
    out: dict = {"per_place": {}, "per_frame": {}, "thresholds": {}}
    for key in keys:
        out["per_place"][key] = {}
        for name, s in groups.items():
            p, n = s.values(key)
            out["per_place"][key][name] = {"auc": auc(p, n), "n_pos": int(p.size),
                                           "n_neg": int(n.size)}
    out["per_frame"]["score"] = {}
    for name, s in groups.items():
        p, n = s.frames()
        out["per_frame"]["score"][name] = {"auc": auc(p, n), "n_pos": int(p.size),
                                           "n_neg": int(n.size)}
    for name, s in groups.items():
        p, n = s.values("score")
        fp, fn = s.frames()
        out["thresholds"][name] = {
            "per_place": [threshold_at_fpr(p, n, f) for f in PLACE_FPRS],
            "per_frame": [threshold_at_fpr(fp, fn, f) for f in FRAME_FPRS]}
    return out


def plot_separation(samplers: dict, path) -> None:
    """Per map key (and the per-frame maximum of the final score): the positive and
    negative score distributions of each sampler and the ROC curves with their AUC."""
    import matplotlib  # deferred: heavy, and only a plot needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(samplers)
    keys = RegionSampler.merged(samplers.values()).keys()
    rows = [(k, "per place", lambda s, k=k: s.values(k)) for k in keys]
    rows.append(("score", "per frame (frame maximum)", lambda s: s.frames()))
    fig, axes = plt.subplots(len(rows), len(names) + 1,
                             figsize=(4.2 * (len(names) + 1), 2.8 * len(rows)), squeeze=False)
    styles = ("-", "--", ":")
    for r, (key, kind, get) in enumerate(rows):
        roc_ax = axes[r, -1]
        for c, name in enumerate(names):
            p, n = get(samplers[name])
            p, n = p[np.isfinite(p)], n[np.isfinite(n)]
            ax = axes[r, c]
            if p.size and n.size:
                lo, hi = np.percentile(np.r_[p, n], [0.0, 99.9])
                bins = np.linspace(lo, hi if hi > lo else lo + 1.0, 60)
                ax.hist(n, bins=bins, density=True, alpha=0.5, color="tab:red",
                        label=f"non-diver ({n.size})")
                ax.hist(p, bins=bins, density=True, alpha=0.5, color="tab:green",
                        label=f"diver ({p.size})")
                ax.set_yscale("log")
                a = auc(p, n)
                fpr, tpr = roc_curve(p, n)
                roc_ax.plot(fpr, tpr, styles[c % 3], label=f"{name}: AUC {a:.3f}")
            else:
                ax.text(0.5, 0.5, "no samples of both kinds", ha="center",
                        transform=ax.transAxes)
            ax.set_title(f"{key}, {kind}: {name}", fontsize=9)
            ax.legend(fontsize=7)
        roc_ax.plot([0, 1], [0, 1], color="grey", lw=0.5)
        roc_ax.set_xlabel("false-positive rate")
        roc_ax.set_ylabel("true-positive rate")
        roc_ax.set_title(f"ROC: {key}, {kind}", fontsize=9)
        roc_ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
