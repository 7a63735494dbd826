"""Scalp maps of band power: 10–20 electrode positions and their interpolation over the head.

Positions (:data:`ELECTRODES_XY`) are the 10–20 system's in the usual azimuthal projection seen
from above, nose up (+y), right ear +x, in units of the head circle (radius 1 = the
Fpz–T8–Oz–T7 line): F3/F4 at ±39.9° from the nose and P3/P4 at ±140.1° (their mirror images
front to back), all at 0.688 of the radius. Between electrodes the map is an inverse-distance-weighted mean (Shepard, power 2)::

    v(x) = Σ_i w_i(x) v_i / Σ_i w_i(x),   w_i(x) = 1 / ‖x − x_i‖²

which equals v_i at electrode i and stays within [min v_i, max v_i] everywhere; outside the
head circle the map is undefined (NaN). With four electrodes a map shows where the power is,
not a spatial estimate between them.
"""

from __future__ import annotations

import math

import numpy as np

from cowlift_drake.errors import AnalysisError


def _polar(theta_deg: float, radius: float) -> tuple[float, float]:
    t = math.radians(theta_deg)
    return radius * math.sin(t), radius * math.cos(t)


#: 2-D electrode positions (head-circle units, nose +y).
ELECTRODES_XY: dict[str, tuple[float, float]] = {
    "F3": _polar(-39.9, 0.688), "F4": _polar(39.9, 0.688),
    "P3": _polar(-140.1, 0.688), "P4": _polar(140.1, 0.688),
}


def idw(values: dict[str, float], points_xy: np.ndarray) -> np.ndarray:
    """The inverse-distance-weighted map of ``values`` (electrode → value) at ``points_xy``
    (..., 2) (module docstring); exactly ``values[e]`` at electrode e's position.

    Raises:
        AnalysisError: an electrode without a position, a non-finite value, or no value.
    """
    if not values:
        raise AnalysisError("scalp map: no electrode values")
    unknown = sorted(set(values) - set(ELECTRODES_XY))
    if unknown:
        raise AnalysisError(f"scalp map: no position for electrode(s) {', '.join(unknown)} "
                            f"(known: {', '.join(ELECTRODES_XY)})")
    names = list(values)
    v_i = np.array([values[k] for k in names], float)
    if not np.all(np.isfinite(v_i)):
        raise AnalysisError(f"scalp map: non-finite value in {values}")
    p_i = np.array([ELECTRODES_XY[k] for k in names], float)
    shape = np.shape(points_xy)[:-1]
    pts = np.asarray(points_xy, float).reshape(-1, 2)
    d2 = (pts[:, 0, None] - p_i[:, 0]) ** 2 + (pts[:, 1, None] - p_i[:, 1]) ** 2
    at = d2 < 1e-18                        # a point on an electrode takes its value
    w = 1.0 / np.where(at, 1.0, d2)
    v = (w @ v_i) / w.sum(axis=-1)
    on = at.any(axis=-1)
    v[on] = v_i[np.argmax(at[on], axis=-1)]
    return v.reshape(shape)


def interpolate(values: dict[str, float], n: int = 101
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The map of ``values`` (electrode name → value) on an ``n × n`` grid over [−1, 1]²:
    returns ``(x, y, v)`` (``v`` NaN outside the head circle). Errors as :func:`idw`."""
    x, y = np.meshgrid(np.linspace(-1.0, 1.0, n), np.linspace(-1.0, 1.0, n))
    v = idw(values, np.stack([x, y], axis=-1))
    v[x ** 2 + y ** 2 > 1.0] = np.nan
    return x, y, v
