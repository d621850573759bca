"""Single-stroke pen templates of the digits 0-9 and the minimum-jerk time law that writes them.

A clean-room re-implementation of the synthetic-MNIST recipe (dissertation Sec. 3.5.2; the recipe is
summarised in docs/guides/datasets.md): each digit is an ordered list of waypoints built from lines and
elliptic arcs in a layout box 2 units wide and 4 tall (y up), with every length and angle perturbed.
On top of the recipe's mild parameter noise, `variation` adds what makes handwriting differ in shape:
optional flags and hooks, slant, width, and a smooth random deformation of the whole stroke. Only what
shows in the image varies: where a closed loop starts or how far it overlaps itself does not, so it is fixed.

The time law is the recipe's: the path is parameterised by normalised chord length and traversed with
the minimum-jerk profile s(t) = 10 r^3 - 15 r^4 + 6 r^5, r = t / duration, through a shape-preserving
piecewise-cubic (PCHIP) interpolation, so every digit starts and ends at rest with one bell-shaped speed.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.interpolate import PchipInterpolator

HEIGHT, WIDTH = 4.0, 2.0  # layout box (units); the renderer maps 7 units to the 40 px image


class _Pen:
    """Accumulates waypoints; angles in degrees, counter-clockwise from +x, y up."""

    def __init__(self) -> None:
        self.points: list[tuple[float, float]] = [(0.0, 0.0)]

    @property
    def at(self) -> np.ndarray:
        return np.array(self.points[-1])

    def line(self, length: float, angle: float, steps: int = 2) -> None:
        """Straight segment of `length` units in direction `angle`, as `steps` equal parts."""
        x0, y0 = self.points[-1]
        dx, dy = math.cos(math.radians(angle)), math.sin(math.radians(angle))
        self.points += [(x0 + length * dx * k / steps, y0 + length * dy * k / steps) for k in range(1, steps + 1)]

    def arc(self, rx: float, ry: float, start: float, sweep: float, steps: int) -> None:
        """Arc of the ellipse (rx, ry) whose point at angle `start` is the pen; positive `sweep` is clockwise."""
        x0, y0 = self.points[-1]
        cx, cy = x0 - rx * math.cos(math.radians(start)), y0 - ry * math.sin(math.radians(start))
        for k in range(1, steps + 1):
            a = math.radians(start - sweep * k / steps)
            self.points.append((cx + rx * math.cos(a), cy + ry * math.sin(a)))


def _zero(pen: _Pen, u: Callable[[], float], v: float, rng: np.random.Generator) -> None:
    rx, ry = WIDTH / 2 * (1 + 0.15 * v * u()), HEIGHT / 2 * (1 + 0.06 * v * u())
    # From the top, counter-clockwise as people do, closing with a small overlap. Start and sweep are fixed:
    # on a closed loop neither shows in the image, and a trajectory the image cannot tell is not learnable.
    pen.points = [(0.0, ry)]
    pen.arc(rx, ry, 90, -370, 18)


def _one(pen: _Pen, u: Callable[[], float], v: float, rng: np.random.Generator) -> None:
    if rng.random() < 0.6:  # lead-in flag
        pen.line(HEIGHT / 4 * (1 + 0.3 * v * u()), 50 + 15 * v * u())
    pen.line(HEIGHT * (1 + 0.08 * v * u()), -90 + 6 * v * u(), steps=3)


def _two(pen: _Pen, u: Callable[[], float], v: float, rng: np.random.Generator) -> None:
    r = WIDTH / 2 * (1 + 0.12 * v * u())
    ry = r * (1 + 0.15 * v * u())
    start = 155 + 12 * v * u()
    top = ry * (1 - math.sin(math.radians(start)))  # height of the bowl's top above the pen
    pen.arc(r, ry, start, 200 + 20 * v * u(), 10)
    bottom = top - HEIGHT * (1 + 0.06 * v * u())
    angle = -125 + 8 * v * u()
    pen.line((pen.at[1] - bottom) / abs(math.sin(math.radians(angle))), angle, steps=3)
    if rng.random() < 0.25:  # a small loop at the corner
        pen.arc(0.25, 0.25, 180 + angle, -300, 8)
    pen.line(WIDTH * (1 + 0.2 * v * u()), 5 * v * u())


def _three(pen: _Pen, u: Callable[[], float], v: float, rng: np.random.Generator) -> None:
    r1 = WIDTH / 2 * (1 + 0.12 * v * u())
    pen.arc(r1, r1 * (0.9 + 0.1 * v * u()), 155 + 12 * v * u(), 250 + 20 * v * u(), 9)
    r2 = WIDTH / 2 * (1.1 + 0.12 * v * u())
    pen.arc(r2, r2 * (0.95 + 0.1 * v * u()), 90 + 10 * v * u(), 250 + 20 * v * u(), 9)


def _four(pen: _Pen, u: Callable[[], float], v: float, rng: np.random.Generator) -> None:
    pen.line(WIDTH * (1 + 0.1 * v * u()), 180 + 5 * v * u())
    diagonal = math.degrees(math.atan2(HEIGHT, WIDTH)) + 4 * v * u()
    pen.line(2 / 3 * HEIGHT / abs(math.sin(math.radians(diagonal))) * (1 + 0.06 * v * u()), diagonal)
    pen.line(HEIGHT * (1 + 0.08 * v * u()), -90 + 4 * v * u(), steps=3)


def _five(pen: _Pen, u: Callable[[], float], v: float, rng: np.random.Generator) -> None:
    r = WIDTH / 2 * (1 + 0.1 * v * u())
    pen.line(WIDTH * (1 + 0.1 * v * u()), 180 + 8 * v * u())
    pen.line((HEIGHT - 2 * r) * (1 + 0.1 * v * u()), -90 + 6 * v * u())
    pen.line(r * (0.6 + 0.3 * v * u()), 5 * v * u())
    pen.arc(r, r * (1 + 0.1 * v * u()), 90, 240 + 15 * v * u(), 10)


def _six(pen: _Pen, u: Callable[[], float], v: float, rng: np.random.Generator) -> None:
    rx, ry = WIDTH / 2 * (1 + 0.12 * v * u()), HEIGHT / 2 * (1 + 0.06 * v * u())
    start = 60 + 12 * v * u()
    pen.arc(rx, ry, start, -(270 - start), 9)  # down the left side to the bottom
    r2 = WIDTH / 2 * (0.95 + 0.1 * v * u())
    pen.arc(r2, r2 * (1 + 0.1 * v * u()), 270, -330, 14)  # the bowl, tangent at the bottom; its end hides in ink


def _seven(pen: _Pen, u: Callable[[], float], v: float, rng: np.random.Generator) -> None:
    pen.line(WIDTH * (1 + 0.12 * v * u()), 6 * v * u())
    angle = -90 - math.degrees(math.atan(WIDTH / HEIGHT)) + 6 * v * u()
    pen.line(HEIGHT / abs(math.sin(math.radians(angle))) * (1 + 0.06 * v * u()), angle, steps=3)


def _eight(pen: _Pen, u: Callable[[], float], v: float, rng: np.random.Generator) -> None:
    rx1, ry1 = WIDTH / 2 * (0.85 + 0.1 * v * u()), HEIGHT / 4 * (1 + 0.08 * v * u())
    tilt = 20 * v * u()
    pen.arc(rx1, ry1, -90 + tilt, -360, 16)  # upper loop, counter-clockwise from the waist
    rx2, ry2 = WIDTH / 2 * (0.95 + 0.1 * v * u()), HEIGHT / 4 * (1 + 0.08 * v * u())
    pen.arc(rx2, ry2, 90 + tilt, 360, 16)  # lower loop, clockwise from the waist


def _nine(pen: _Pen, u: Callable[[], float], v: float, rng: np.random.Generator) -> None:
    r = WIDTH / 2 * (1 + 0.1 * v * u())
    ry = r * (1 + 0.1 * v * u())
    pen.arc(r, ry, 0, -360, 16)  # the loop, counter-clockwise from its right (closed: no visible overlap)
    pen.line((HEIGHT - 2 * ry) * (1 + 0.1 * v * u()), -95 + 6 * v * u(), steps=3)
    if rng.random() < 0.5:  # a hook to the left at the foot
        pen.arc(0.4, 0.4, 0, 90, 4)


_TEMPLATES = (_zero, _one, _two, _three, _four, _five, _six, _seven, _eight, _nine)


def digit_waypoints(digit: int, rng: np.random.Generator, variation: float = 1.0) -> np.ndarray:
    """Waypoints (P, 2) of one random stroke of `digit`, in layout units (y up), centred at the origin.

    `variation` scales every random perturbation (0: the template with its random style choices only;
    1: the default handwriting variability).
    """
    if not 0 <= digit <= 9:
        raise ValueError(f"digit must be in 0..9, got {digit}")
    if variation < 0:
        raise ValueError(f"variation must be >= 0, got {variation}")

    def u() -> float:
        return float(rng.uniform(-1.0, 1.0))

    pen = _Pen()
    _TEMPLATES[digit](pen, u, variation, rng)
    pts = np.asarray(pen.points)

    # Handwriting variability: slant, width, a smooth deformation and a little per-point wobble.
    pts[:, 0] = pts[:, 0] * (1 + 0.12 * variation * u()) + 0.2 * variation * u() * pts[:, 1]
    for _ in range(2):
        direction = rng.normal(size=2)
        freq = rng.uniform(0.4, 1.2, size=2)
        pts += 0.1 * variation * u() * np.outer(np.sin(pts @ freq + rng.uniform(0, 2 * np.pi)), direction)
    pts += rng.normal(scale=0.02 * variation, size=pts.shape)

    keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-6]  # PCHIP needs distinct nodes
    pts = pts[keep]
    return pts - (pts.min(0) + pts.max(0)) / 2


def minimum_jerk_path(waypoints: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Positions (T, 2) along `waypoints` at `times` (s, from 0 to the duration times[-1]).

    Chord-length parameter q in [0, 1], minimum-jerk time law s(t), PCHIP in q (docstring of the module).
    """
    chord = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(waypoints, axis=0), axis=1))]
    if len(chord) < 2 or chord[-1] <= 0:
        raise ValueError("a stroke needs at least two distinct waypoints")
    r = (times - times[0]) / (times[-1] - times[0])
    s = r**3 * (10 - 15 * r + 6 * r**2)
    return PchipInterpolator(chord / chord[-1], waypoints, axis=0)(s)
