"""A small numpy rasteriser for the allocentric view of SweepToTop, at any image size (no pygame, no OpenGL).

The camera shows [-1.122, 1.122]^2 (the arena with a 1.02x zoom-out), +y up, so image rows run from y = 1.122
down, shifted by 1/384 of the image right and down as the original's frames are. Shapes are filled with hard
edges, as the original draws them: the outline colour covers the shape grown by 0.63 px (at 384; all widths
scale with the image), the fill colour the shape inset by 0.01. Each shape is rasterised from a signed
distance over its bounding box only: for convex polygons the largest signed distance to an edge line, for
circles the distance to the centre minus the radius, for the (non-convex) star the distance to its boundary
with the sign from its convex pieces. The static part (outside, arena, goal band) is drawn once per size.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from irlbench.tasks.xmagical import entities as E


@lru_cache(maxsize=8)
def _background(size: int) -> np.ndarray:
    scale = size / (2 * E.VIEW_HALF)
    shift = E.CAMERA_SHIFT * size
    c = (np.arange(size) + 0.5 - shift) / scale  # pixel centres in world units, before the sign
    x, y = (c - E.VIEW_HALF)[None, :], (E.VIEW_HALF - c)[:, None]
    img = np.empty((size, size, 3), np.uint8)
    img[:] = E.OUTSIDE
    box = np.maximum(np.abs(x), np.abs(y)) - E.ARENA_HALF  # signed distance to the arena square (max norm)
    img[box <= E.LINE_HALF] = E.ARENA_LINE
    img[box <= -E.LINE_HALF] = E.BACKGROUND
    gl, gb, gr, gt = E.GOAL_BB
    goal = np.maximum(np.maximum(gl - x, x - gr), np.maximum(gb - y, y - gt))
    img[goal <= E.LINE_HALF] = E.GOAL_LINE
    img[goal <= -E.LINE_HALF] = E.GOAL_FILL
    img.setflags(write=False)
    return img


class Renderer:
    """Draws a :class:`~irlbench.tasks.xmagical.physics.SweepWorld` as an (size, size, 3) uint8 image."""

    def __init__(self, size: int):
        if not isinstance(size, (int, np.integer)) or size < 8:
            from irlbench.tasks.errors import ConfigError

            raise ConfigError(f"image size must be an integer >= 8, got {size!r}")
        self.size = int(size)
        self.scale = self.size / (2 * E.VIEW_HALF)
        self.grow = E.SHAPE_GROW * self.scale
        self.inset = E.SHAPE_INSET * self.scale
        self.shift = E.CAMERA_SHIFT * self.size
        self._flip = np.array([self.scale, -self.scale])
        self._offset = np.array([E.VIEW_HALF * self.scale + self.shift] * 2)
        self.centres = np.arange(self.size, dtype=np.float64) + 0.5
        self._layer: np.ndarray | None = None
        self._layer_key: tuple | None = None

    # --- coordinates --------------------------------------------------------------------------------------

    def to_px(self, pts: np.ndarray) -> np.ndarray:
        """World (n, 2) -> pixel (n, 2) as (column, row), continuous."""
        return pts * self._flip + self._offset

    def _window(self, lo, hi, pad: float) -> tuple[int, int, int, int] | None:
        (lx, ly), (hx, hy) = lo.tolist(), hi.tolist()
        x0 = max(int(math.floor(lx - pad)), 0)
        y0 = max(int(math.floor(ly - pad)), 0)
        x1 = min(int(math.ceil(hx + pad)) + 1, self.size)
        y1 = min(int(math.ceil(hy + pad)) + 1, self.size)
        if x0 >= x1 or y0 >= y1:
            return None
        return x0, y0, x1, y1

    # --- primitives ---------------------------------------------------------------------------------------

    def _paint(self, img_v: np.ndarray, win, inside_line: np.ndarray, inside_fill: np.ndarray | None,
               fill, line) -> None:
        # img_v is the image viewed as one 3-byte item per pixel: one masked store per colour.
        x0, y0, x1, y1 = win
        sub = img_v[y0:y1, x0:x1]
        if line is None:
            sub[inside_line] = fill
            return
        sub[inside_line] = line
        sub[inside_fill] = fill

    @staticmethod
    def _masks(px: np.ndarray, ts: tuple[float, ...], Y: np.ndarray, X: np.ndarray) -> np.ndarray:
        """Masks (len(ts), h, w) of the pixel centres within distance t (px) of the convex polygon ``px``.

        "Within t" is in the max-of-edge-lines sense (each edge line moved out by t). Per row that set is an
        interval of x, bounded by the edges whose normals point left (lo) and right (hi): two comparisons.
        The few edges are handled in plain Python; numpy works only on whole rows and windows.
        """
        pts = px.tolist()
        n = len(pts)
        area = sum(pts[i - 1][0] * pts[i][1] - pts[i][0] * pts[i - 1][1] for i in range(n))
        sign = 1.0 if area > 0 else -1.0  # world CCW polygons are clockwise in image rows
        lo_p, lo_q, hi_p, hi_q, flat_ny, flat_c = [], [], [], [], [], []
        for i in range(n):
            (x0, y0), (x1, y1) = pts[i - 1], pts[i]
            dx, dy = x1 - x0, y1 - y0
            L = math.hypot(dx, dy)
            if L < 1e-12:
                continue
            nx, ny = sign * dy / L, -sign * dx / L
            c = nx * x0 + ny * y0
            if abs(nx) < 1e-9:  # a horizontal edge bounds rows, not columns
                flat_ny.append(ny)
                flat_c.append(c)
            elif nx > 0:  # x <= (c + t - ny y) / nx
                hi_p.append([(c + t) / nx for t in ts])
                hi_q.append(ny / nx)
            else:
                lo_p.append([(c + t) / nx for t in ts])
                lo_q.append(ny / nx)
        if not lo_p or not hi_p:
            return np.zeros((len(ts), len(Y), len(X)), bool)
        lo = (np.array(lo_p).T[:, :, None] - np.multiply.outer(lo_q, Y)[None]).max(axis=1)  # (T, h)
        hi = (np.array(hi_p).T[:, :, None] - np.multiply.outer(hi_q, Y)[None]).min(axis=1)
        if flat_ny:
            lim = np.add.outer(ts, flat_c)[:, :, None]  # (T, F, 1)
            lo[(np.multiply.outer(flat_ny, Y)[None] > lim).any(axis=1)] = np.inf
        return (X[None, None, :] >= lo[:, :, None]) & (X[None, None, :] <= hi[:, :, None])

    def polygon(self, img_v, verts_world: np.ndarray, fill, line=None, rounding: float = 0.0) -> None:
        px = self.to_px(verts_world)
        r = rounding * self.scale
        win = self._window(px.min(0), px.max(0), self.grow + r + 1)
        if win is None:
            return
        x0, y0, x1, y1 = win
        X, Y = self.centres[x0:x1], self.centres[y0:y1]
        if line is None:
            self._paint(img_v, win, self._masks(px, (r,), Y, X)[0], None, fill, None)
        else:
            m = self._masks(px, (r + self.grow, r - self.inset), Y, X)
            self._paint(img_v, win, m[0], m[1], fill, line)

    def circle(self, img_v, centre_world: tuple[float, float], radius: float, fill, line=None) -> None:
        c = self.to_px(np.array([centre_world], dtype=np.float64))[0]
        r = radius * self.scale
        win = self._window(c - r, c + r, self.grow + 1)
        if win is None:
            return
        x0, y0, x1, y1 = win
        dx = (self.centres[x0:x1] - c[0]) ** 2
        dy = (self.centres[y0:y1] - c[1]) ** 2
        d2 = dy[:, None] + dx[None, :]
        if line is None:
            self._paint(img_v, win, d2 <= r * r, None, fill, None)
        else:
            inner = max(r - self.inset, 0.0)
            self._paint(img_v, win, d2 <= (r + self.grow) ** 2, d2 <= inner * inner, fill, line)

    def star(self, img_v, outline_world: np.ndarray, pieces_world: list[np.ndarray], fill, line) -> None:
        px = self.to_px(outline_world)
        win = self._window(px.min(0), px.max(0), self.grow + 1)
        if win is None:
            return
        x0, y0, x1, y1 = win
        X, Y = self.centres[x0:x1], self.centres[y0:y1]
        inside = np.zeros((len(Y), len(X)), bool)
        for piece in pieces_world:
            inside |= self._masks(self.to_px(piece), (0.0,), Y, X)[0]
        # Distance to the boundary segments (the pieces' shared edges are not outlined).
        dist = None
        q = np.roll(px, -1, axis=0)
        for a, b in zip(px, q):
            ab = b - a
            t = ((X - a[0])[None, :] * ab[0] + (Y - a[1])[:, None] * ab[1]) / float(ab @ ab)
            np.clip(t, 0.0, 1.0, out=t)
            d = np.hypot((X - a[0])[None, :] - t * ab[0], (Y - a[1])[:, None] - t * ab[1])
            dist = d if dist is None else np.minimum(dist, d, out=dist)
        self._paint(img_v, win, inside | (dist <= self.grow), inside & (dist >= self.inset), fill, line)

    # --- the scene ----------------------------------------------------------------------------------------

    def render(self, world, colors: list[str]) -> np.ndarray:
        """The allocentric frame of ``world`` (a SweepWorld); ``colors`` names each block's colour."""
        # Blocks at rest are drawn once: the background with the blocks is kept while their poses (exactly)
        # and colours stay the same, and the robot is drawn on a copy of it.
        key = (id(world), tuple(colors), tuple((d.body.position.x, d.body.position.y, d.body.angle)
                                               for d in world.debris))
        if key == self._layer_key:
            img = self._layer.copy()
            self._robot(img.view(_PIXEL).reshape(self.size, self.size), world.robot)
            return img
        img = _background(self.size).copy()
        img_v = img.view(_PIXEL).reshape(self.size, self.size)
        for debris, color in zip(world.debris, colors):
            fill, line = _DEBRIS_V[color]
            g = debris.geom
            body = debris.body
            pos = body.position
            if g.is_circle:
                self.circle(img_v, (pos.x, pos.y), g.radius, fill, line)
                continue
            T = _transform(pos.x, pos.y, body.angle)
            if g.shape == "star":
                self.star(img_v, T(g.outline), [T(p) for p in g.pieces], fill, line)
            else:
                self.polygon(img_v, T(g.outline), fill, line, g.radius)
        self._layer, self._layer_key = img.copy(), key
        self._robot(img_v, world.robot)
        return img

    def _robot(self, img_v, robot) -> None:
        emb = robot.emb
        for finger, parts in zip(robot.fingers, _FINGERS):
            T = _transform(finger.position.x, finger.position.y, finger.angle)
            for part in parts:
                self.polygon(img_v, T(part), _V["finger_fill"], _V["finger_line"])
        body = robot.body
        x, y, a = body.position.x, body.position.y, body.angle
        T = _transform(x, y, a)
        if emb.has_fingers:
            self.circle(img_v, (x, y), E.ROBOT_RADIUS, _V["robot_fill"], _V["robot_line"])
        else:
            w, h = emb.width / 2, emb.height / 2
            self.polygon(img_v, T(np.array([(-w, -h), (w, -h), (w, h), (-w, h)])), _V["robot_fill"], _V["robot_line"])
        ex, ey = emb.eyes
        eyes = T(np.array([(-ex, ey), (ex, ey)]))
        for eye, pupil in zip(eyes, robot.pupils):
            self.circle(img_v, (eye[0], eye[1]), E.EYE_RADIUS, _V["eye"])
            p = pupil.angle
            self.circle(img_v, (eye[0] - E.PUPIL_OFFSET * math.sin(p), eye[1] + E.PUPIL_OFFSET * math.cos(p)),
                        E.PUPIL_RADIUS, _V["pupil"])


_PIXEL = np.dtype((np.void, 3))


def _v(rgb: tuple[int, int, int]) -> np.ndarray:
    return np.frombuffer(bytes(rgb), dtype=_PIXEL)[0]


_V = {"finger_fill": _v(E.FINGER_FILL), "finger_line": _v(E.FINGER_LINE), "robot_fill": _v(E.ROBOT_FILL),
      "robot_line": _v(E.ROBOT_LINE), "eye": _v(E.EYE_WHITE), "pupil": _v(E.PUPIL)}
_DEBRIS_V = {name: (_v(fill), _v(line)) for name, (fill, line) in E.DEBRIS_COLORS.items()}
_FINGERS = tuple(tuple(np.asarray(p) for p in E.finger_polygons(left)) for left in (True, False))


def _transform(x: float, y: float, angle: float):
    c, s = math.cos(angle), math.sin(angle)
    R = np.array([[c, s], [-s, c]])  # row vectors: p @ R == rotate(p)

    def apply(pts: np.ndarray) -> np.ndarray:
        out = pts @ R
        out[:, 0] += x
        out[:, 1] += y
        return out

    return apply
