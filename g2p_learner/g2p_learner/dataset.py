"""The learner's data: recorded segments of (angles, activations) and the training pairs built from them.

What is kept is the raw record of every babbling run and refinement trial (a *segment*): the
tick times, the 8 measured joint angles and the 12 activations sent at each tick. Training
pairs are derived from it on demand, so nothing is lost if the derivation changes:

- Kinematics: q, q' and q'' come from the measured angles alone, by a Savitzky-Golay filter
  (a least-squares polynomial fit over a centred window, differentiated analytically). It is
  non-causal, which is fine offline, and it is the same for simulation and hardware because it
  sees only the encoder angles. Samples within half a window of a segment's ends are dropped.
- Pairing: the activation sent at tick i is paired with the kinematics at tick i + lag, since
  tension (and so acceleration) follows the command only after the tension loop, the motor
  and the link delay. ``lag_ticks`` = 0 gives the plain G2P pairing.
- Per leg: leg l's inputs are its (hip, knee) q, q', q'' (6 values, in that order) and its
  outputs the activations of its three tendons (m0, m1, m2).

Sample weights are computed per leg and sample (see :meth:`Dataset.weights`): per segment,
for lifelong learning after a plant change (:class:`Weighting`), times a mask that drops the
samples where a joint of the leg rests against one of its ends. The ends are not told to the
learner: they are the extreme angles seen while babbling. Against a hard stop the kinematics
say nothing about the activations (the stop takes up any torque), and random babbling spends
much of its time there, so those samples would only teach the maps the babbling average.
Data sets save to and load from a single ``.npz`` file.
"""
from __future__ import annotations

import itertools
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from g2p_common.names import LEGS, N_JOINTS, N_TENDONS, leg_joint_indices, leg_tendon_indices

N_LEGS = len(LEGS)
N_INPUTS = 6
N_OUTPUTS = 3
KINDS = ("babble", "trial")
WEIGHTING_SCHEMES = ("uniform", "recency")


def savgol_coefficients(window: int, order: int, deriv: int, dt_s: float) -> np.ndarray:
    """Convolution weights of a Savitzky-Golay derivative at the window's centre.

    Args:
        window: odd number of samples in the window (> order).
        order: degree of the fitted polynomial.
        deriv: which derivative (0 = smoothed value).
        dt_s: sample period (s).

    Returns:
        ``window`` weights w such that ``sum(w[j] * x[i - h + j])`` is the derivative at i
        (h = window // 2).

    Raises:
        ValueError: for an even window, a window not larger than the order, or deriv > order.
    """
    if window % 2 != 1 or window <= order:
        raise ValueError(f"smoothing window must be odd and larger than the order, got window={window}, order={order}")
    if not 0 <= deriv <= order:
        raise ValueError(f"derivative {deriv} needs a polynomial order >= {deriv}, got {order}")
    h = window // 2
    x = np.arange(-h, h + 1, dtype=np.float64)
    vander = np.vander(x, order + 1, increasing=True)  # window x (order+1)
    pinv = np.linalg.pinv(vander)  # (order+1) x window: row k gives coefficient of x^k
    factorial = float(np.prod(np.arange(1, deriv + 1))) if deriv > 0 else 1.0
    return pinv[deriv] * factorial / dt_s**deriv


@dataclass(frozen=True)
class Smoothing:
    """The offline differentiator: Savitzky-Golay window (ticks, odd) and polynomial order."""

    window: int = 9
    order: int = 3

    def validate(self) -> None:
        savgol_coefficients(self.window, self.order, min(2, self.order), 1.0)
        if self.order < 2:
            raise ValueError(f"smoothing order must be >= 2 to give accelerations, got {self.order}")


def differentiate(t_s: np.ndarray, q: np.ndarray, smoothing: Smoothing) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Smoothed q, q', q'' of a uniformly sampled series, non-causally.

    Args:
        t_s: (n,) sample times (s), increasing, nearly uniform.
        q: (n, k) angles.
        smoothing: window and order.

    Returns:
        (q, q', q''), each (n - 2h, k) for the samples i = h .. n-h-1 (h = window // 2).

    Raises:
        ValueError: if there are fewer samples than one window, the times are not increasing,
            or the sampling is far from uniform (a gap in the record).
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    n = t_s.size
    if n < smoothing.window:
        raise ValueError(f"a segment needs at least {smoothing.window} samples to differentiate, got {n}")
    dt = np.diff(t_s)
    if np.any(dt <= 0):
        raise ValueError("sample times must increase strictly")
    dt_s = float(np.median(dt))
    if np.max(np.abs(dt - dt_s)) > 0.5 * dt_s:
        raise ValueError(f"sampling is not uniform (median period {dt_s:.4g} s, max deviation "
                         f"{np.max(np.abs(dt - dt_s)):.4g} s): split the record at gaps")
    h = smoothing.window // 2
    out = []
    for deriv in (0, 1, 2):
        w = savgol_coefficients(smoothing.window, smoothing.order, deriv, dt_s)
        # Correlation with w along time for every channel: sum_j w[j] q[i - h + j].
        windows = np.lib.stride_tricks.sliding_window_view(q, smoothing.window, axis=0)  # (n-2h, k, window)
        out.append(windows @ w)
    assert out[0].shape[0] == n - 2 * h
    return out[0], out[1], out[2]


def split_at_gaps(t_s: np.ndarray, factor: float = 1.5) -> list[tuple[int, int]]:
    """Index ranges [a, b) of a record's stretches whose steps stay within ``factor`` of the median step.

    A step longer than ``factor`` x the median (a gap) or shorter than ``2 - factor`` x the
    median (a late sample followed by one on time, as software-timed sampling on hardware
    gives) ends a stretch; with the default 1.5 every stretch passes :func:`differentiate`'s
    uniformity check (each step within half a period of the median).

    Raises:
        ValueError: if the times do not increase strictly.
    """
    t_s = np.asarray(t_s, dtype=np.float64).reshape(-1)
    if t_s.size < 2:
        return [(0, t_s.size)]
    dt = np.diff(t_s)
    if np.any(dt <= 0):
        raise ValueError("sample times must increase strictly")
    med = np.median(dt)
    cuts = np.flatnonzero(np.abs(dt - med) > (factor - 1.0) * med) + 1
    edges = [0, *cuts.tolist(), t_s.size]
    return list(itertools.pairwise(edges))


def pairs_from_stream(
    t_s: np.ndarray,
    position: np.ndarray,
    activation: np.ndarray,
    lag_ticks: int,
    smoothing: Smoothing,
) -> tuple[np.ndarray, np.ndarray]:
    """Training pairs of one continuous record.

    Args:
        t_s: (n,) tick times (s).
        position: (n, 8) measured joint angles (rad), joint order of docs/interfaces.md.
        activation: (n, 12) activations sent at those ticks, tendon order of docs/interfaces.md.
        lag_ticks: the activation of tick i is paired with the kinematics of tick i + lag.
        smoothing: the differentiator's settings.

    Returns:
        X (4, m, 6) per-leg kinematics [q_hip, q_knee, q'_hip, q'_knee, q''_hip, q''_knee] and
        Y (4, m, 3) per-leg activations [m0, m1, m2]; m may be 0 for a short record.

    Raises:
        ValueError: on inconsistent shapes, a negative lag, or non-finite values.
    """
    t_s = np.asarray(t_s, dtype=np.float64).reshape(-1)
    position = np.asarray(position, dtype=np.float64)
    activation = np.asarray(activation, dtype=np.float64)
    n = t_s.size
    if position.shape != (n, N_JOINTS) or activation.shape != (n, N_TENDONS):
        raise ValueError(f"expected positions ({n}, {N_JOINTS}) and activations ({n}, {N_TENDONS}), "
                         f"got {position.shape} and {activation.shape}")
    if lag_ticks < 0:
        raise ValueError(f"lag_ticks must be >= 0, got {lag_ticks}")
    if not (np.all(np.isfinite(position)) and np.all(np.isfinite(activation))):
        raise ValueError("a record with NaN or infinite values cannot be used for training")
    h = smoothing.window // 2
    empty = np.zeros((N_LEGS, 0, N_INPUTS)), np.zeros((N_LEGS, 0, N_OUTPUTS))
    if n < smoothing.window + lag_ticks:
        return empty
    q, qd, qdd = differentiate(t_s, position, smoothing)  # valid for ticks h .. n-h-1
    # Kinematics of tick j = h + r lives at row r. Activation index i pairs with j = i + lag.
    i0 = max(0, h - lag_ticks)
    i1 = n - h - lag_ticks  # exclusive
    if i1 <= i0:
        return empty
    rows = np.arange(i0, i1) + lag_ticks - h
    X = np.empty((N_LEGS, rows.size, N_INPUTS))
    Y = np.empty((N_LEGS, rows.size, N_OUTPUTS))
    for li, leg in enumerate(LEGS):
        j = list(leg_joint_indices(leg))
        X[li] = np.concatenate([q[rows][:, j], qd[rows][:, j], qdd[rows][:, j]], axis=1)
        Y[li] = activation[i0:i1][:, list(leg_tendon_indices(leg))]
    return X, Y


@dataclass(frozen=True)
class Weighting:
    """How much each segment's samples count in training.

    Attributes:
        scheme: ``uniform`` (every sample alike: the plain G2P append) or ``recency``: a
            sample of a segment ``age`` segments older than the newest weighs
            ``max(floor, 0.5 ** (age / half_life))`` (the newest weighs 1).
        half_life: segments after which a segment's weight halves (recency only).
        floor: smallest relative weight of an old segment (recency only, in (0, 1]).
        babble_weight: factor on the weight of babbling samples against refinement samples
            (1 = the plain append). Below 1, what the legs did on the task's path outweighs the
            babbling there, while the babbling still covers the rest of the space.
    """

    scheme: str = "uniform"
    half_life: float = 3.0
    floor: float = 0.1
    babble_weight: float = 1.0

    def validate(self) -> None:
        if self.scheme not in WEIGHTING_SCHEMES:
            raise ValueError(f"weighting scheme must be one of {WEIGHTING_SCHEMES}, got {self.scheme!r}")
        if not self.half_life > 0:
            raise ValueError(f"weighting half_life must be > 0, got {self.half_life}")
        if not 0 < self.floor <= 1:
            raise ValueError(f"weighting floor must be in (0, 1], got {self.floor}")
        if not (np.isfinite(self.babble_weight) and self.babble_weight > 0):
            raise ValueError(f"babble_weight must be finite and > 0, got {self.babble_weight}")


@dataclass
class Segment:
    """One continuous record: a babbling run or a refinement trial."""

    kind: str
    index: int
    t_s: np.ndarray
    position: np.ndarray
    activation: np.ndarray
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"segment kind must be one of {KINDS}, got {self.kind!r}")
        self.t_s = np.asarray(self.t_s, dtype=np.float64).reshape(-1)
        self.position = np.asarray(self.position, dtype=np.float64).reshape(-1, N_JOINTS)
        self.activation = np.asarray(self.activation, dtype=np.float64).reshape(-1, N_TENDONS)
        n = self.t_s.size
        if self.position.shape[0] != n or self.activation.shape[0] != n:
            raise ValueError(f"segment arrays disagree in length: {n} times, {self.position.shape[0]} "
                             f"positions, {self.activation.shape[0]} activations")

    def __len__(self) -> int:
        return int(self.t_s.size)


class Dataset:
    """All data so far, as segments, with the derived per-leg training pairs.

    Args:
        lag_ticks: pairing lag (see :func:`pairs_from_stream`).
        smoothing: the offline differentiator.
    """

    def __init__(self, lag_ticks: int = 0, smoothing: Smoothing | None = None, limit_margin_rad: float = 0.0) -> None:
        if not limit_margin_rad >= 0:
            raise ValueError(f"limit_margin_rad must be >= 0, got {limit_margin_rad}")
        self.limit_margin_rad = float(limit_margin_rad)
        self.smoothing = smoothing or Smoothing()
        self.smoothing.validate()
        if lag_ticks < 0:
            raise ValueError(f"lag_ticks must be >= 0, got {lag_ticks}")
        self.lag_ticks = int(lag_ticks)
        self.segments: list[Segment] = []
        self._X: list[np.ndarray] = []
        self._Y: list[np.ndarray] = []

    def __len__(self) -> int:
        """Number of training pairs (per leg)."""
        return int(sum(x.shape[1] for x in self._X))

    @property
    def n_babble(self) -> int:
        """Training pairs that come from babbling."""
        return int(sum(x.shape[1] for x, s in zip(self._X, self.segments, strict=True) if s.kind == "babble"))

    def append(self, segment: Segment) -> int:
        """Add a record; return how many training pairs it gave.

        A record with gaps (ticks that never reached the learner) is differentiated piece by
        piece between the gaps.

        Raises:
            ValueError: if the record has non-finite values or no piece long enough to
                differentiate.
        """
        X, Y = self.pairs(segment)
        self.segments.append(segment)
        self._X.append(X)
        self._Y.append(Y)
        return int(X.shape[1])

    def set_pairing(self, lag_ticks: int, smoothing: Smoothing | None = None) -> None:
        """Re-derive every training pair with another lag (and smoothing)."""
        smoothing = smoothing or self.smoothing
        smoothing.validate()
        old = self.lag_ticks, self.smoothing
        self.lag_ticks, self.smoothing = int(lag_ticks), smoothing
        try:
            pairs = [self.pairs(s) for s in self.segments]
        except ValueError:
            self.lag_ticks, self.smoothing = old
            raise
        self._X = [p[0] for p in pairs]
        self._Y = [p[1] for p in pairs]

    def pairs(self, seg: Segment) -> tuple[np.ndarray, np.ndarray]:
        """The training pairs a record would give, X (4, n, 6), Y (4, n, 3), without adding it.

        Raises:
            ValueError: if no piece of the record is long enough to differentiate.
        """
        pieces = split_at_gaps(seg.t_s)
        need = self.smoothing.window + self.lag_ticks
        parts = [pairs_from_stream(seg.t_s[a:b], seg.position[a:b], seg.activation[a:b], self.lag_ticks,
                                   self.smoothing) for a, b in pieces if b - a >= need]
        if not parts:
            raise ValueError(f"no stretch of the record without gaps is {self.smoothing.window + self.lag_ticks} "
                             f"ticks long ({len(seg)} ticks in {len(pieces)} piece(s))")
        return np.concatenate([p[0] for p in parts], axis=1), np.concatenate([p[1] for p in parts], axis=1)

    def arrays(self, kinds: tuple[str, ...] = KINDS) -> tuple[np.ndarray, np.ndarray]:
        """All training pairs of the given kinds: X (4, n, 6), Y (4, n, 3)."""
        xs = [x for x, s in zip(self._X, self.segments, strict=True) if s.kind in kinds]
        ys = [y for y, s in zip(self._Y, self.segments, strict=True) if s.kind in kinds]
        if not xs:
            return np.zeros((N_LEGS, 0, N_INPUTS)), np.zeros((N_LEGS, 0, N_OUTPUTS))
        return np.concatenate(xs, axis=1), np.concatenate(ys, axis=1)

    def segment_arrays(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """The training pairs of segment ``i``: X (4, n, 6), Y (4, n, 3)."""
        return self._X[i], self._Y[i]

    def segment_sizes(self) -> np.ndarray:
        """Training pairs of each segment, in order."""
        return np.array([x.shape[1] for x in self._X], dtype=np.int64)

    def joint_ends(self) -> np.ndarray | None:
        """(8, 2) smallest and largest angle of each joint seen while babbling (None before any)."""
        babble = [s.position for s in self.segments if s.kind == "babble" and len(s)]
        if not babble:
            return None
        q = np.concatenate(babble, axis=0)
        return np.stack([q.min(axis=0), q.max(axis=0)], axis=1)

    def free_mask(self, X: np.ndarray) -> np.ndarray:
        """(4, n) True where no joint of the leg is within ``limit_margin_rad`` of its babbling ends."""
        ends = self.joint_ends()
        if ends is None or self.limit_margin_rad <= 0:
            return np.ones(X.shape[:2], dtype=bool)
        joints = np.array([leg_joint_indices(leg) for leg in LEGS])  # (4, 2)
        lo = ends[joints, 0][:, None, :] + self.limit_margin_rad  # (4, 1, 2)
        hi = ends[joints, 1][:, None, :] - self.limit_margin_rad
        q = X[:, :, 0:2]
        return np.all((q > lo) & (q < hi), axis=2)

    def weights(self, weighting: Weighting) -> np.ndarray:
        """Per-leg sample weights (4, n), in the order of :meth:`arrays`.

        The segment weighting times the free-of-stops mask, normalised so that each leg's
        weights average 1 over the samples that count.
        """
        weighting.validate()
        sizes = np.array([x.shape[1] for x in self._X], dtype=np.float64)
        if sizes.sum() == 0:
            return np.zeros((N_LEGS, 0))
        if weighting.scheme == "uniform":
            per_seg = np.ones_like(sizes)
        else:
            age = np.arange(len(sizes))[::-1].astype(np.float64)  # the newest segment has age 0
            per_seg = np.maximum(weighting.floor, 0.5 ** (age / weighting.half_life))
        if weighting.babble_weight != 1.0:
            per_seg = per_seg * np.array([weighting.babble_weight if s.kind == "babble" else 1.0
                                          for s in self.segments])
        mask = self.free_mask(self.arrays()[0])
        # A leg that never left the neighbourhood of its ends (a very short babbling run)
        # keeps all its samples rather than none.
        mask[~mask.any(axis=1)] = True
        w = np.repeat(per_seg, sizes.astype(np.int64))[None, :] * mask
        total = w.sum(axis=1, keepdims=True)
        return np.where(total > 0, w * w.shape[1] / np.maximum(total, 1e-12), 0.0)

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> None:
        """Write every segment to one ``.npz`` file (atomically: a temporary file, then rename)."""
        path = Path(path)
        n = [len(s) for s in self.segments]
        arrays = {
            "lag_ticks": np.array(self.lag_ticks),
            "limit_margin_rad": np.array(self.limit_margin_rad),
            "smoothing": np.array([self.smoothing.window, self.smoothing.order]),
            "seg_kind": np.array([s.kind for s in self.segments], dtype="<U8"),
            "seg_index": np.array([s.index for s in self.segments], dtype=np.int64),
            "seg_len": np.array(n, dtype=np.int64),
            "t_s": _cat([s.t_s for s in self.segments], (0,)),
            "position": _cat([s.position for s in self.segments], (0, N_JOINTS)),
            "activation": _cat([s.activation for s in self.segments], (0, N_TENDONS)),
        }
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, **arrays)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> Dataset:
        """Read a data set written by :meth:`save`.

        Raises:
            FileNotFoundError: if the file is missing.
            ValueError: if it is not a learner data set.
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no data set at {path}")
        with np.load(path, allow_pickle=False) as f:
            missing = {"lag_ticks", "smoothing", "seg_kind", "seg_index", "seg_len", "t_s", "position",
                       "activation"} - set(f.files)
            if missing:
                raise ValueError(f"{path} is not a learner data set (missing {sorted(missing)})")
            window, order = (int(v) for v in f["smoothing"])
            margin = float(f["limit_margin_rad"]) if "limit_margin_rad" in f.files else 0.0
            ds = cls(int(f["lag_ticks"]), Smoothing(window, order), margin)
            offsets = np.concatenate([[0], np.cumsum(f["seg_len"])])
            t, pos, act = f["t_s"], f["position"], f["activation"]
            for k, (kind, index) in enumerate(zip(f["seg_kind"], f["seg_index"], strict=True)):
                a, b = offsets[k], offsets[k + 1]
                ds.append(Segment(str(kind), int(index), t[a:b], pos[a:b], act[a:b]))
        return ds


def _cat(parts: list[np.ndarray], empty_shape: tuple[int, ...]) -> np.ndarray:
    return np.concatenate(parts, axis=0) if parts else np.zeros(empty_shape)
