"""Signed distance field (ESDF) of the robot centre to radius-inflated obstacles.

``ESDF(p)`` is the signed distance (m) from a robot centre at map-frame point ``p`` to the
obstacles inflated by the robot radius: positive in free space, zero at contact, negative inside.
Its gradient is the outward contact normal (pointing away from the obstacle). Obstacles are the
occupied and (by default) unknown cells; beyond the map edge everything counts as obstacle.

Construction (sub-cell boundary, then exact distances to it):

1. **Crossings.** Every pair of 4-neighbour cell centres with one obstacle and one free cell is a
   crossing of the boundary (marching squares on the cell-centre lattice, 0.5 level: zero lies
   between the two centres). Crossings are chained into closed contours, obstacle on the left.
2. **Local fit.** The true boundary crosses the segment between the pair's centres, so the
   midpoint is off by at most half a cell along the pair's axis, i.e. ``|n . axis| / 2`` along the
   normal. A weighted least-squares parabola through the contour neighbours (Gaussian weights of
   scale ``EsdfConfig.smoothing_sigma`` cells, times that information: the steps of a shallow
   staircase locate an edge best) gives each crossing a sub-cell point and outward normal; where
   the centred fit is poor (a corner) a one-sided line fit replaces it, so corners stay sharp;
   neighbours whose normals disagree (the other side of a corner or of a thin wall) get no weight,
   and crossings whose fitted normal ended far from their first frame are refitted in their own.
3. **Tangent segments.** Each crossing stands for a piece of its tangent line that reaches the
   neighbouring crossings' tangent lines (so two edges meet at their intersection: the corner); a
   single crossing that chamfers a corner is moved to its neighbours' intersection.
4. **Distances.** scipy's exact EDT feature transform gives every cell its nearest boundary cell;
   in free space and up to ``8`` cells inside obstacles the distance is to the nearest tangent
   segment of that cell's crossings, improved by propagating each cell's best crossing to its
   4-neighbours until nothing improves (so the field has no jumps: it is 1-Lipschitz between free
   cell centres). Deeper inside obstacles it is the distance to the boundary cell's mean point.
   The sign is the cell's (obstacle: negative), and the radius is subtracted.

Queries (value, gradient, normal field, Jacobian) interpolate bilinearly between cell centres;
beyond the outermost cell centres the distance continues linearly, ``d(p) = B(q) - |p - q|``
with ``q`` the nearest point of the sampled rectangle, so value and gradient stay consistent (and
keep falling: outside is obstacle). Two interpolants are exposed, each with its exact derivative:

* the **distance** ``d(p)``: bilinear on the value grid; ``query`` returns it with its exact
  gradient (the Jacobian the contact-distance factor and the EKF use);
* the **normal field** ``n(p)``: bilinear on a grid of unit normals (the direction from the
  nearest sub-cell boundary point); ``normal`` returns it with its exact 2x2 Jacobian. It is a
  smoother estimate of the contact normal than the derivative of the bilinear distance (which is
  piecewise in each cell); its norm drops below 1 across medial axes, where the normal is
  ambiguous. Outside the sampled grid it is held at its nearest sample.

Accuracy: ``scripts/measure_normals.py`` measures the normal-direction and value errors against
analytic shapes (:mod:`graphbounce.testing.shapes`); the figures are in the README's ESDF section.

The package has three parts: :mod:`.field` (the :class:`ESDF` and its queries),
:mod:`.boundary` (construction steps 1-3: crossings, local fit, corners, tangent segments) and
:mod:`.build` (step 4 and :func:`build_esdf`). Import from ``graphbounce.core.esdf``.
"""

from graphbounce.core.esdf.build import build_esdf
from graphbounce.core.esdf.field import ESDF, EsdfConfig

__all__ = ["ESDF", "EsdfConfig", "build_esdf"]
