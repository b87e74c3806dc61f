"""The 2-D unicycle motion model (eq. 8: :mod:`estimators.motion`) and the closed-form
dead-reckoning windows (:mod:`estimators.odometry`); this module names them."""

from .motion import (
           apply_phi,
           as_batch,
           f64,
           first_outside,
           integrate,
           integrate_vehicle,
           rot,
           vehicle_rows,
           wrap,
           wrap1,
)
from .odometry import ALL_VEHICLES, OdometryBlock, as_q

__all__ = ["rot", "wrap", "wrap1", "integrate", "integrate_vehicle", "OdometryBlock", "apply_phi",
           "as_q", "f64", "vehicle_rows", "as_batch", "first_outside", "ALL_VEHICLES"]
