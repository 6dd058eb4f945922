"""Write the rounded hexagon of examples/rounded-hexagon.ngc as a point table (profiles/2.csv).

A hexagon whose corners are arcs of a quarter of its inradius, its radius sampled every degree
from the index (corners at 0, 60, .. deg), the deviation from the mean circle scaled to 20 um
p-p: the relief a fast tool servo can cut within its stroke. Run from examples/:

    python rounded_hexagon_profile.py > profiles/2.csv
"""
import numpy as np
def rounded_hexagon_radius(n_points=360, corner_share=0.25, pp_um=20.0):
    """Angles (deg) and radial deviations (um, + outward) of the rounded hexagon.

    Parameters
    ----------
    n_points : int
        Points per revolution, evenly spaced from 0 deg.
    corner_share : float
        Corner radius as a share of the inradius.
    pp_um : float
        Peak-to-peak of the deviation, um.

    Returns
    -------
    angle_deg, radius_um : numpy.ndarray

    Examples
    --------
    >>> a, r = rounded_hexagon_radius()
    >>> a.size, float(np.ptp(r).round(6)), float(r[0].round(6))       # a corner at 0 deg
    (360, 20.0, 10.0)
    """
    a = 1.0; rc = corner_share * a; b = a - rc          # inner hexagon inradius b, offset by rc
    R = b / np.cos(np.pi / 6)                            # inner hexagon's corner radius
    pts = []
    for k in range(6):
        c = np.exp(1j * (np.pi / 3 * k))                 # corner direction (corners at 0, 60..)
        corner = R * c
        # arc around the corner from the flat before to the flat after
        phi = np.linspace(np.pi / 3 * k - np.pi / 6, np.pi / 3 * k + np.pi / 6, 400)
        pts.append(corner + rc * np.exp(1j * phi))
        # flat to the next corner
        n_dir = np.exp(1j * (np.pi / 3 * k + np.pi / 6))
        nxt = R * np.exp(1j * (np.pi / 3 * (k + 1)))
        p0, p1 = corner + rc * n_dir, nxt + rc * n_dir
        pts.append(p0 + (p1 - p0) * np.linspace(0, 1, 400))
    z = np.concatenate(pts)
    ang = np.mod(np.angle(z), 2 * np.pi); rad = np.abs(z)
    o = np.argsort(ang); ang, rad = ang[o], rad[o]
    th = np.arange(n_points) * 2 * np.pi / n_points
    r = np.interp(th, np.concatenate([ang - 2*np.pi, ang, ang + 2*np.pi]), np.tile(rad, 3))
    dev = r - 0.5 * (r.max() + r.min())
    return np.degrees(th), dev / np.ptp(dev) * pp_um
if __name__ == "__main__":
    ang, rad = rounded_hexagon_radius()
    print("# rounded hexagon: 6 flats, corners rounded (corner radius a quarter of the inradius),")
    print("# scaled to 20 um p-p radial deviation from the mean circle; corners at 0, 60, .. deg")
    print("angle_deg,radius_um")
    for a, r in zip(ang, rad):
        print(f"{a:g},{r:.4f}")
