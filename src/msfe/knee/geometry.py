"""Parametric knee shapes (docs/theory.md part G): surfaces as functions, reference integrals.

Coordinates are mm in the FEA frame of DESIGN.md section 4 for a right knee: x lateral ->
medial, y toward the hip, z = x cross y (anterior). Femoral and patellar shapes are given
in the femoral FEA frame at the reference pose (coincident with the tibial frame); tibial
and meniscal shapes in the tibial frame.

The reference volumes and areas here are integrals of the exact shape functions by
composite Gauss-Legendre quadrature over the exact footprints; they share no code with
the meshes, so comparing the two checks the mesher.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# ---------------------------------------------------------------- quadrature


def gauss_panels(a: float, b: float, panels: int, order: int = 8, breaks=()):
    """Composite Gauss-Legendre nodes and weights on [a, b], panels split at breaks."""
    edges = np.unique(np.concatenate([[a, b], [x for x in breaks if a < x < b]]))
    xg, wg = np.polynomial.legendre.leggauss(order)
    xs, ws = [], []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        e = np.linspace(lo, hi, max(1, int(round(panels * (hi - lo) / (b - a)))) + 1)
        h = np.diff(e)[:, None]
        xs.append((e[:-1, None] + 0.5 * h * (xg[None] + 1)).ravel())
        ws.append((0.5 * h * wg[None]).ravel())
    return np.concatenate(xs), np.concatenate(ws)


def _surface_area_density(P, du: float, dv: float, u, v):
    """|dP/du x dP/dv| by central differences of the exact parametrisation P(u, v)."""
    Pu = (P(u + du, v) - P(u - du, v)) / (2 * du)
    Pv = (P(u, v + dv) - P(u, v - dv)) / (2 * dv)
    return np.linalg.norm(np.cross(Pu, Pv), axis=-1)


def smoothstep(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3 - 2 * t)


# ---------------------------------------------------------------- tibial plateau


@dataclass
class Plateau:
    """Elliptical cartilage plateau: bone surface y = b(x, z), vertical thickness t(rho).

    b = y0 + tan(slope) dz + ks dz^2 / 2 + kf dx^2 / 2 (ks, kf > 0 concave), dx = x - cx,
    dz = z - cz; rho^2 = (dx/b_ml)^2 + (dz/a_ap)^2; t = t0 (1 - taper rho^2), rho <= 1.
    """

    cx: float
    cz: float
    a_ap: float
    b_ml: float
    y0: float
    slope_deg: float
    ks: float
    kf: float
    t0: float
    taper: float

    def rho2(self, x, z):
        return ((x - self.cx) / self.b_ml) ** 2 + ((z - self.cz) / self.a_ap) ** 2

    def bone_y(self, x, z):
        dx, dz = x - self.cx, z - self.cz
        return (
            self.y0 + np.tan(np.deg2rad(self.slope_deg)) * dz
            + 0.5 * self.ks * dz**2 + 0.5 * self.kf * dx**2
        )

    def thickness(self, x, z):
        return self.t0 * (1 - self.taper * np.minimum(self.rho2(x, z), 1.0))

    def top_y(self, x, z):
        return self.bone_y(x, z) + self.thickness(x, z)

    def from_disk(self, uv):
        """Unit-disk coordinates -> (x, z) on the ellipse footprint."""
        return self.cx + self.b_ml * uv[:, 0], self.cz + self.a_ap * uv[:, 1]

    def reference_volume(self) -> float:
        # vertical columns over the ellipse: int t dA = pi a b t0 (1 - taper / 2)
        return np.pi * self.a_ap * self.b_ml * self.t0 * (1 - 0.5 * self.taper)

    def reference_area(self, which: str = "articular") -> float:
        f = self.top_y if which == "articular" else self.bone_y
        rho, wr = gauss_panels(0.0, 1.0, 40)
        phi, wp = gauss_panels(0.0, 2 * np.pi, 80)
        R, PH = np.meshgrid(rho, phi, indexing="ij")

        def P(r, p):
            x = self.cx + self.b_ml * r * np.cos(p)
            z = self.cz + self.a_ap * r * np.sin(p)
            return np.stack([x, f(x, z), z], axis=-1)

        dA = _surface_area_density(P, 1e-6, 1e-6, R, PH)
        return float(np.einsum("i,j,ij->", wr, wp, dA))


# ---------------------------------------------------------------- femur


@dataclass
class Femur:
    """Femoral cartilage on a cylinder about the femoral x axis (flexion axis).

    Angle theta about x from the distal direction (-y) toward anterior (+z); a point at
    radius r is (x, -r cos theta, r sin theta). Bone radius
        r_b = R0 - max(|x| - xc, 0)^2 / (2 rho_f) - w min(|x| - xc, 0)^2 / (2 rho_f)
                 - (1 - w) g exp(-(x / s_g)^2),
    w(theta) = 1 on the condyles, 0 on the trochlea, smoothstep over theta_notch +- blend:
    each condyle is convex in the coronal plane (radius rho_f) and the outer edges keep
    falling off over the trochlea, whose sulcus is a Gaussian groove of depth g.
    Cartilage: x in [-(xc + hw_out), xc + hw_out], theta in [theta_post, theta_ant], minus
    the intercondylar notch |x| < xc - hw for theta < theta_notch; thickness t radial.
    hw_out (default hw): the condyles' outer (medial / lateral) half-width, so that the
    cartilage can reach past the menisci while the notch keeps its width.
    """

    R0: float
    t: float
    rho_f: float
    xc: float
    hw: float
    th_post: float  # rad
    th_notch: float
    th_ant: float
    blend: float
    g: float
    s_g: float
    hw_out: float | None = None

    @property
    def hw_o(self) -> float:
        return self.hw if self.hw_out is None else self.hw_out

    def w(self, th):
        return 1.0 - smoothstep((th - (self.th_notch - self.blend)) / (2 * self.blend))

    def r_bone(self, th, x):
        w = self.w(th)
        d = np.abs(x) - self.xc
        return (
            self.R0 - (np.maximum(d, 0) ** 2 + w * np.minimum(d, 0) ** 2) / (2 * self.rho_f)
            - (1 - w) * self.g * np.exp(-((x / self.s_g) ** 2))
        )

    def r_art(self, th, x):
        return self.r_bone(th, x) + self.t

    @staticmethod
    def point(th, x, r):
        return np.stack([x, -r * np.cos(th), r * np.sin(th)], axis=-1)

    @property
    def x_breaks(self):
        a, b = self.xc - self.hw, self.xc + self.hw_o
        return np.array([-b, -a, a, b])

    def lower_surface_y(self, x, z, flex_rad: float, dy: float, offset: float = 0.0):
        """y of the (extended) articular surface + offset above (x, z) in the tibial frame.

        The femur is rotated by flex_rad about x and moved by dy along y; the global angle
        about the axis is theta - flex, solved by fixed-point iteration of
        z = r(theta) sin(theta - flex).
        """
        x = np.asarray(x, float)
        z = np.asarray(z, float)
        tg = np.zeros(np.broadcast(x, z).shape)
        for _ in range(60):
            r = self.r_art(tg + flex_rad, x) + offset
            new = np.arcsin(np.clip(z / r, -1.0, 1.0))
            if np.max(np.abs(new - tg)) < 1e-13:
                tg = new
                break
            tg = new
        r = self.r_art(tg + flex_rad, x) + offset
        return dy - r * np.cos(tg)

    def _regions(self):
        """Rectangles (x0, x1, th0, th1) covering the cartilage, split at kinks."""
        xb = self.x_breaks
        t0, tn, t1 = self.th_post, self.th_notch, self.th_ant
        rects = [(xb[0], xb[1], t0, t1), (xb[2], xb[3], t0, t1), (xb[1], 0.0, tn, t1),
                 (0.0, xb[2], tn, t1)]
        return rects

    def _integrate(self, density, panels=20) -> float:
        total = 0.0
        thb = (self.th_notch - self.blend, self.th_notch + self.blend)
        for x0, x1, t0, t1 in self._regions():
            xs, wx = gauss_panels(x0, x1, panels, breaks=(-self.xc, self.xc))
            ts, wt = gauss_panels(t0, t1, 2 * panels, breaks=thb)
            X, T = np.meshgrid(xs, ts, indexing="ij")
            total += float(np.einsum("i,j,ij->", wx, wt, density(T, X)))
        return total

    def reference_volume(self) -> float:
        # cylindrical coordinates: dV = r dr dtheta dx
        return self._integrate(lambda T, X: 0.5 * (self.r_art(T, X) ** 2 - self.r_bone(T, X) ** 2))

    def reference_area(self, which: str = "articular") -> float:
        rf = self.r_art if which == "articular" else self.r_bone

        def P(th, x):
            return self.point(th, x, rf(th, x))

        return self._integrate(lambda T, X: _surface_area_density(P, 1e-6, 1e-6, T, X))


# ---------------------------------------------------------------- patella


@dataclass
class Patella:
    """Patellar cartilage facing the trochlea: elliptical footprint in (x, arc length).

    Footprint rho^2 = (x / a_ml)^2 + (R_ref (theta - theta_p) / b_pd)^2 <= 1, with
    R_ref = R0 + t of the femur; articular radius = femoral articular radius + gap, bone
    radius = articular + t0 (1 - taper rho^2), in the femoral frame at the reference pose.
    """

    femur: Femur
    a_ml: float
    b_pd: float
    th_p: float
    t0: float
    taper: float
    gap: float

    @property
    def R_ref(self):
        return self.femur.R0 + self.femur.t

    def from_disk(self, uv):
        return self.a_ml * uv[:, 0], self.th_p + self.b_pd * uv[:, 1] / self.R_ref

    def r_art(self, th, x):
        return self.femur.r_art(th, x) + self.gap

    def r_bone(self, th, x):
        rho2 = (x / self.a_ml) ** 2 + (self.R_ref * (th - self.th_p) / self.b_pd) ** 2
        return self.r_art(th, x) + self.t0 * (1 - self.taper * np.minimum(rho2, 1.0))

    def _integrate(self, density) -> float:
        rho, wr = gauss_panels(0.0, 1.0, 40)
        phi, wp = gauss_panels(0.0, 2 * np.pi, 80)
        R, PH = np.meshgrid(rho, phi, indexing="ij")
        X = self.a_ml * R * np.cos(PH)
        T = self.th_p + self.b_pd * R * np.sin(PH) / self.R_ref
        jac = self.a_ml * self.b_pd / self.R_ref * R
        return float(np.einsum("i,j,ij->", wr, wp, density(T, X) * jac))

    def reference_volume(self) -> float:
        return self._integrate(lambda T, X: 0.5 * (self.r_bone(T, X) ** 2 - self.r_art(T, X) ** 2))

    def reference_area(self, which: str = "articular") -> float:
        rf = self.r_art if which == "articular" else self.r_bone

        def P(th, x):
            return Femur.point(th, x, rf(th, x))

        return self._integrate(lambda T, X: _surface_area_density(P, 1e-6, 1e-6, T, X))


# ---------------------------------------------------------------- menisci


@dataclass
class Meniscus:
    """Wedge meniscus over an annular sector about (cx, cz) in the x-z plane.

    Angle phi from +x toward +z; the sector spans phi_open + gap/2 .. phi_open + 360 - gap/2
    (the opening faces the intercondylar region). Bottom: the tibial articular surface
    (extended over the plateau rim at the rim thickness) + gap_tibia; top: bottom + the wedge
    height h(r) = h_in + (h_out - h_in) (r - r_in) / (r_out - r_in), lowered where needed to
    stay a radial distance gap outside the femoral articular surface at the start pose, and
    by the edge relief c(x) = clip(d + w, 0, w)^2 / (2 rho) below the femoral condyle's
    medial and lateral cartilage edges, d = max(|x| - (xc + hw_out), xc - hw - |x|) the
    distance outside the nearer edge: the meniscus falls away from the condyle over its last w mm and stays w^2 / (2 rho)
    below the extended surface beyond, so the edge of the condylar cartilage (a corner) does
    not bear on the meniscus. The wedge height tapers toward each horn tip (horn_factor:
    the horns run out into their root attachments) (docs/theory.md part G).
    """

    plateau: Plateau
    femur: Femur
    cx: float
    cz: float
    r_in: float
    r_out: float
    phi_open: float  # rad
    gap_angle: float  # rad
    h_in: float
    h_out: float
    gap: float
    flex: float = 0.0  # start pose of the femur
    dy: float = 0.0
    gap_tibia: float = 0.0  # clearance above the tibial cartilage (the menisci rest on it)
    relief_w: float = 0.0  # mm, edge relief starts this far inside the condyle edges
    relief_rho: float = 5.0  # mm, radius of the relief's fall-away
    horn_taper: float = 0.0  # rad of arc over which each horn's height tapers (0: off)
    horn_ratio: float = 1.0  # wedge height at the horn tips, as a fraction of h(r)

    @property
    def phi_range(self):
        a = self.phi_open + 0.5 * self.gap_angle
        return a, a + 2 * np.pi - self.gap_angle

    def xz(self, r, phi):
        return self.cx + r * np.cos(phi), self.cz + r * np.sin(phi)

    def bottom_y(self, x, z):
        return self.plateau.top_y(x, z) + self.gap_tibia

    def horn_factor(self, x, z):
        """1 - (1 - ratio) S(1 - delta / taper): the wedge height's factor, falling
        smoothly (S(t) = 3t^2 - 2t^3) from 1 at `horn_taper` of arc from the nearer horn
        tip to `horn_ratio` at the tip; delta is the angle from that tip."""
        if self.horn_taper <= 0.0:
            return np.ones_like(np.asarray(x, float))
        a, b = self.phi_range
        phi = np.arctan2(np.asarray(z) - self.cz, np.asarray(x) - self.cx)
        def arc(d):  # |d| wrapped to [0, pi]: a point a hair into the opening is at a tip
            return np.abs(np.mod(d + np.pi, 2.0 * np.pi) - np.pi)

        delta = np.minimum(arc(phi - a), arc(b - phi))
        t = np.clip(1.0 - delta / self.horn_taper, 0.0, 1.0)
        return 1.0 - (1.0 - self.horn_ratio) * t * t * (3.0 - 2.0 * t)

    def wedge_height(self, x, z, r):
        h = self.h_in + (self.h_out - self.h_in) * (r - self.r_in) / (self.r_out - self.r_in)
        return h * self.horn_factor(x, z)

    def top_y(self, x, z, r):
        bot = self.bottom_y(x, z)
        h = self.wedge_height(x, z, r)
        # the femoral surface offset by gap along its radius (= its normal on the cylinder)
        fem = self.femur.lower_surface_y(x, z, self.flex, self.dy, offset=self.gap)
        return bot + np.minimum(h, fem - self.edge_relief(x) - bot)

    def edge_relief(self, x):
        if self.relief_w <= 0.0:
            return np.zeros_like(np.asarray(x, float))
        f, ax = self.femur, np.abs(x)
        d = np.maximum(ax - (f.xc + f.hw_o), (f.xc - f.hw) - ax)
        return np.clip(d + self.relief_w, 0.0, self.relief_w) ** 2 / (2.0 * self.relief_rho)

    def _integrate(self, density) -> float:
        r, wr = gauss_panels(self.r_in, self.r_out, 20)
        p, wp = gauss_panels(*self.phi_range, 80)
        R, PH = np.meshgrid(r, p, indexing="ij")
        return float(np.einsum("i,j,ij->", wr, wp, density(R, PH) * R))

    def reference_volume(self) -> float:
        def dens(R, PH):
            x, z = self.xz(R, PH)
            return self.top_y(x, z, R) - self.bottom_y(x, z)

        return self._integrate(dens)

    def reference_area(self, which: str = "femoral") -> float:
        def P(r, p):
            x, z = self.xz(r, p)
            y = self.top_y(x, z, r) if which == "femoral" else self.bottom_y(x, z)
            return np.stack([x, y, z], axis=-1)

        def dens(R, PH):  # area density per dr dphi; _integrate multiplies by r
            return _surface_area_density(P, 1e-6, 1e-7, R, PH) / R

        return self._integrate(dens)


# ---------------------------------------------------------------- frames


def fea_frame(medial_epicondyle, lateral_epicondyle, hip_centre):
    """FEA frame of DESIGN.md section 4 from landmarks: (origin (3,), R (3, 3) columns x y z).

    origin = epicondyle midpoint; x = lateral -> medial; y = the part of origin -> hip
    orthogonal to x; z = x cross y. Raises ValueError for coincident or collinear landmarks.
    """
    m = np.asarray(medial_epicondyle, float)
    lat = np.asarray(lateral_epicondyle, float)
    h = np.asarray(hip_centre, float)
    o = 0.5 * (m + lat)
    x = m - lat
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("medial and lateral epicondyles coincide")
    x /= np.linalg.norm(x)
    y = (h - o) - np.dot(h - o, x) * x
    if np.linalg.norm(y) < 1e-6 * max(1.0, np.linalg.norm(h - o)):
        raise ValueError("hip centre lies on the epicondylar axis")
    y /= np.linalg.norm(y)
    return o, np.stack([x, y, np.cross(x, y)], axis=1)


def flexion_angle(flexion_deg) -> np.ndarray:
    """Rotation angle (rad) about +x (lateral -> medial) of the femur in the tibial FEA frame
    at a knee flexion (deg): minus the flexion. Flexion moves the distal tibia posteriorly
    relative to the femur (tibia = Rx(+a) femur, part B section 2); with the tibia fixed the
    femur turns by Rx(-a), its y axis (toward the hip) toward -z, so the posterior condyles
    come down onto the tibia (docs/theory.md part G 2.5)."""
    return -np.deg2rad(flexion_deg)


def rot_x(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])
