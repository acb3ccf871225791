"""A plain vectorised numpy implementation of the Monte Carlo outage estimator.

It is written from the model (docs/model.md, antenna to outage) independently of the Rust core, so it serves
twice: as the baseline of ``bench_outage.py`` and, in the tests, as a second
implementation that must count exactly the same outage events on the same draws.
Nothing in the package imports it.
"""

from __future__ import annotations

import numpy as np

C = 299_792_458.0
K_B = 1.380649e-23


def dirichlet(n: int, psi: np.ndarray) -> np.ndarray:
    """sin(n psi/2) / (n sin(psi/2)), 1 where sin(psi/2) = 0 (its limit is +-1)."""
    half = 0.5 * psi
    den = n * np.sin(half)
    num = np.sin(n * half)
    small = np.abs(den) < 1e-12
    safe = np.where(small, 1.0, den)
    limit = np.cos(n * half) / np.cos(half)  # l'Hopital
    return np.where(small, limit, num / safe)


def pattern(n: int, cx: np.ndarray, cy: np.ndarray) -> np.ndarray:
    """Power pattern for direction cosines along the panel axes, d = lambda/2."""
    return (dirichlet(n, np.pi * cx) * dirichlet(n, np.pi * cy)) ** 2


def g0_lattice(n: int) -> float:
    p = np.arange(-(n - 1), n)
    w = n - np.abs(p)
    rho = np.hypot(p[:, None], p[None, :])
    x = np.pi * rho
    sinc = np.where(x == 0, 1.0, np.sin(x) / np.where(x == 0, 1.0, x))
    return float(n**4 / np.sum(w[:, None] * w[None, :] * sinc))


def panel_axes(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x' = normalize(e_z x u) (e_x when degenerate), y' = u x x'."""
    ez = np.array([0.0, 0.0, 1.0])
    cross = np.cross(ez, u)
    norm = np.linalg.norm(cross, axis=1, keepdims=True)
    x = np.where(norm < 1e-9, np.array([1.0, 0.0, 0.0]), cross / np.where(norm < 1e-9, 1.0, norm))
    y = np.cross(u, x)
    return x, y


def paper_angles(uav: np.ndarray, sbs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The paper's spatial angles theta_x_ij, theta_y_ij (law of cosines in the x-z and
    y-z planes, argument clipped to [-1, 1]), (M, M) radians, 0 on the diagonal."""
    out = []
    for axis in (0, 1):
        du = uav[axis] - sbs[:, axis]
        z2 = uav[2] ** 2
        num = du[:, None] ** 2 + du[None, :] ** 2 + 2 * z2 - (sbs[:, None, axis] - sbs[None, :, axis]) ** 2
        den = 2 * np.sqrt((du[:, None] ** 2 + z2) * (du[None, :] ** 2 + z2))
        theta = np.arccos(np.clip(num / den, -1.0, 1.0))
        np.fill_diagonal(theta, 0.0)
        out.append(theta)
    return out[0], out[1]


def sinr(
    uav: np.ndarray,
    sbs: np.ndarray,
    theta_x: np.ndarray,
    theta_y: np.ndarray,
    *,
    geometry: str = "exact3d",
    los: bool = True,
    nlos_loss_db: float | None = None,
    n: int = 20,
    n_s: int = 20,
    pt_w: float = 0.01,
    fc_hz: float = 140e9,
    k_abs: float = 2.13e-4,
    bandwidth_hz: float = 10e9,
    noise_figure_db: float = 10.0,
    temperature_k: float = 290.0,
) -> np.ndarray:
    """SINR (S, M) of every link for each fluctuation draw.

    ``geometry="exact3d"``: the panel frames rotate with the body, ``R = R_y(ty) R_x(tx)``;
    ``"paper"``: separable pattern of the paper's spatial angles plus the fluctuation.
    ``los=False``: the NLoS state, in which an excess loss ``nlos_loss_db`` scales signal
    and interference alike (``None``: the link is blocked, SINR 0).
    """
    uav, sbs = np.asarray(uav, float), np.asarray(sbs, float)
    theta_x, theta_y = np.asarray(theta_x, float), np.asarray(theta_y, float)
    lam = C / fc_hz
    s3 = np.column_stack([sbs, np.zeros(len(sbs))])
    d = s3 - uav
    dist = np.linalg.norm(d, axis=1)
    u = d / dist[:, None]
    g = (lam / (4 * np.pi * dist)) ** 2 * np.exp(-k_abs * dist)
    noise = K_B * temperature_k * bandwidth_hz * 10 ** (noise_figure_db / 10)
    g0u, g0s = g0_lattice(n), g0_lattice(n_s)

    if geometry == "exact3d":
        ax, ay = panel_axes(u)
        # Body rotation R = R_y(ty) R_x(tx) for every draw, (S, 3, 3).
        ca, sa, cb, sb = np.cos(theta_x), np.sin(theta_x), np.cos(theta_y), np.sin(theta_y)
        zero, one = np.zeros_like(ca), np.ones_like(ca)
        rx = np.stack([one, zero, zero, zero, ca, -sa, zero, sa, ca], axis=-1).reshape(-1, 3, 3)
        ry = np.stack([cb, zero, sb, zero, one, zero, -sb, zero, cb], axis=-1).reshape(-1, 3, 3)
        rot = ry @ rx
        # Direction cosines of u_i along the rotated axes of antenna j: u_i . (R x'_j), (S, M_i, M_j).
        cx = u @ (rot @ ax.T)
        cy = u @ (rot @ ay.T)
    elif geometry == "paper":
        tx_ij, ty_ij = paper_angles(uav, sbs)
        cx = np.sin(tx_ij[None] + theta_x[:, None, None])
        cy = np.sin(ty_ij[None] + theta_y[:, None, None])
    else:
        raise ValueError(f"geometry {geometry!r}")
    gains = pattern(n, cx, cy)  # gains[s, i, j]: pattern of antenna j toward S_i

    power = pt_w * g0u * g0s * gains * g[None, :, None]
    if not los:
        if nlos_loss_db is None:
            return np.zeros((len(theta_x), len(sbs)))
        power = power * 10 ** (-nlos_loss_db / 10)
    m = len(sbs)
    eye = np.eye(m, dtype=bool)
    signal = power[:, eye]
    interference = np.where(eye[None], 0.0, power).sum(axis=2)
    return signal / (interference + noise)


def outage_given_los(
    uav: np.ndarray, sbs: np.ndarray, theta_x: np.ndarray, theta_y: np.ndarray, *, gamma_th_db: float = 5.0, **kw
) -> tuple[np.ndarray, np.ndarray]:
    """Per-link outage indicators in LoS for each draw: ``(indicators (S, M) bool, sinr (S, M))``."""
    g = sinr(uav, sbs, theta_x, theta_y, los=True, **kw)
    return g < 10 ** (gamma_th_db / 10), g


def los_probability(uav: np.ndarray, sbs: np.ndarray, a: float = 9.61, b: float = 0.16) -> np.ndarray:
    horiz = np.hypot(sbs[:, 0] - uav[0], sbs[:, 1] - uav[1])
    elev = np.degrees(np.arctan2(uav[2], horiz))
    return 1.0 / (1.0 + a * np.exp(-b * (elev - a)))


def outage(uav, sbs, theta_x, theta_y, *, gamma_th_db: float = 5.0, nlos_loss_db: float | None = None, **kw):
    """P_out,i = P_LoS q_LoS + (1 - P_LoS) q_NLoS, q the fraction of draws in outage in each
    state (q_NLoS = 1 when NLoS is blocked)."""
    uav, sbs = np.asarray(uav, float), np.asarray(sbs, float)
    th = 10 ** (gamma_th_db / 10)
    q_los = (sinr(uav, sbs, theta_x, theta_y, los=True, **kw) < th).mean(axis=0)
    if nlos_loss_db is None:
        q_nlos = np.ones(len(sbs))
    else:
        q_nlos = (sinr(uav, sbs, theta_x, theta_y, los=False, nlos_loss_db=nlos_loss_db, **kw) < th).mean(axis=0)
    p_los = los_probability(uav, sbs)
    return p_los * q_los + (1.0 - p_los) * q_nlos
