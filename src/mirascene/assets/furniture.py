"""Furniture builders of the procedural library: ``rng -> parts`` in a metric Z-up frame.

Each builder draws its proportions from ``rng`` (sizes in metres, floor at ``z = 0``, front
facing ``-Y``) and returns coloured closed parts; :mod:`mirascene.assets.procedural` joins and
normalises them.
"""

from __future__ import annotations

import numpy as np
import trimesh

from mirascene.assets.primitives import Part, box, capsule, colour, cyl, legs, revolve, rod, sphere


def build_table(rng) -> list[Part]:
    w, d, h = rng.uniform(0.8, 1.8), rng.uniform(0.6, 1.0), rng.uniform(0.68, 0.78)
    top_t = rng.uniform(0.025, 0.06)
    top_c, leg_c = colour(rng, "wood"), colour(rng, rng.choice(["wood", "metal"]))
    if rng.random() < 0.3:  # round pedestal table
        r = d / 2 + 0.1
        return [
            (cyl(r, h - top_t, h, sections=40), top_c),
            (cyl(rng.uniform(0.03, 0.06), 0.02, h - top_t, sections=16), leg_c),
            (cyl(r * rng.uniform(0.4, 0.6), 0.0, 0.02, sections=32), leg_c),
        ]
    parts = [(box((w, d, top_t), (0, 0, h - top_t / 2)), top_c)]
    parts += legs(rng, w / 2, d / 2, h - top_t, rng.uniform(0.03, 0.1), leg_c)
    if rng.random() < 0.5:  # apron
        parts.append((box((w - 0.12, d - 0.12, 0.08), (0, 0, h - top_t - 0.04)), top_c))
    return parts


def build_desk(rng) -> list[Part]:
    w, d, h = rng.uniform(1.0, 1.6), rng.uniform(0.55, 0.8), rng.uniform(0.72, 0.78)
    t = rng.uniform(0.025, 0.04)
    top_c, body_c, knob = colour(rng, "wood"), colour(rng, "wood"), colour(rng, "metal")
    parts = [(box((w, d, t), (0, 0, h - t / 2)), top_c)]
    ped_w = rng.uniform(0.35, 0.45)
    parts.append(
        (box((ped_w, d - 0.04, h - t), (w / 2 - ped_w / 2 - 0.01, 0, (h - t) / 2)), body_c)
    )
    n = int(rng.integers(2, 5))
    for i in range(n):  # drawer handles on the pedestal front
        z = (h - t) * (i + 0.5) / n
        parts.append(
            (box((ped_w * 0.4, 0.02, 0.02), (w / 2 - ped_w / 2 - 0.01, -d / 2 + 0.01, z)), knob)
        )
    parts.append((box((t, d - 0.04, h - t), (-w / 2 + t / 2 + 0.01, 0, (h - t) / 2)), body_c))
    if rng.random() < 0.6:  # modesty panel
        parts.append(
            (
                box((w - ped_w - 0.06, t, (h - t) * 0.5), (-ped_w / 2, d / 2 - 0.05, h * 0.7)),
                body_c,
            )
        )
    return parts


def build_chair(rng) -> list[Part]:
    w, d, seat_h = rng.uniform(0.4, 0.55), rng.uniform(0.4, 0.55), rng.uniform(0.42, 0.48)
    back_h, t = rng.uniform(0.35, 0.55), rng.uniform(0.03, 0.07)
    frame, seat = (
        colour(rng, rng.choice(["wood", "metal"])),
        colour(rng, rng.choice(["wood", "fabric"])),
    )
    parts = [(box((w, d, t), (0, 0, seat_h - t / 2)), seat)]
    parts += legs(rng, w / 2, d / 2, seat_h - t, 0.03, frame)
    top = seat_h + back_h
    for sx in (-1, 1):  # back posts
        parts.append(
            (
                box(
                    (0.035, 0.035, back_h), (sx * (w / 2 - 0.03), d / 2 - 0.03, seat_h + back_h / 2)
                ),
                frame,
            )
        )
    if rng.random() < 0.5:
        parts.append(
            (box((w - 0.04, 0.025, back_h * 0.55), (0, d / 2 - 0.03, top - back_h * 0.3)), seat)
        )
    else:
        for k in range(int(rng.integers(3, 6))):  # slats
            parts.append(
                (
                    box((w - 0.06, 0.02, 0.04), (0, d / 2 - 0.03, seat_h + back_h * (k + 1) / 6)),
                    frame,
                )
            )
        parts.append((box((w - 0.02, 0.03, 0.06), (0, d / 2 - 0.03, top - 0.03)), frame))
    if rng.random() < 0.3:  # armrests
        for sx in (-1, 1):
            parts.append(
                (box((0.04, d * 0.9, 0.03), (sx * (w / 2 - 0.02), 0, seat_h + 0.22)), frame)
            )
            parts.append(
                (
                    box((0.03, 0.03, 0.22), (sx * (w / 2 - 0.02), -d / 2 + 0.05, seat_h + 0.11)),
                    frame,
                )
            )
    return parts


def build_stool(rng) -> list[Part]:
    r, h = rng.uniform(0.15, 0.22), rng.uniform(0.45, 0.8)
    seat_t = rng.uniform(0.03, 0.06)
    seat, frame = (
        colour(rng, rng.choice(["wood", "fabric"])),
        colour(rng, rng.choice(["wood", "metal"])),
    )
    n, splay = int(rng.integers(3, 5)), rng.uniform(1.0, 1.35)
    parts = [(cyl(r, h - seat_t, h, sections=32), seat)]
    for k in range(n):
        a = 2 * np.pi * k / n + np.pi / 4
        top, foot = (
            0.7 * r * np.array([np.cos(a), np.sin(a)]),
            splay * r * np.array([np.cos(a), np.sin(a)]),
        )
        parts.append((rod((*foot, 0.0), (*top, h - seat_t), rng.uniform(0.012, 0.022)), frame))
    if rng.random() < 0.6:  # footrest ring
        ring_r = r * (0.7 + (splay - 0.7) * 0.6)
        ring = trimesh.creation.torus(ring_r, 0.01, major_sections=32, minor_sections=8)
        parts.append((ring.apply_translation((0, 0, h * 0.4)), frame))
    return parts


def build_bench(rng) -> list[Part]:
    w, d, h = rng.uniform(1.0, 1.8), rng.uniform(0.3, 0.45), rng.uniform(0.4, 0.48)
    t = rng.uniform(0.03, 0.06)
    seat, frame = colour(rng, "wood"), colour(rng, rng.choice(["wood", "metal"]))
    slats = int(rng.integers(1, 5))
    parts = [
        (box((w, d / slats - 0.01, t), (0, -d / 2 + (i + 0.5) * d / slats, h - t / 2)), seat)
        for i in range(slats)
    ]
    for sx in (-1, 1):  # panel legs
        parts.append((box((0.05, d * 0.9, h - t), (sx * (w / 2 - 0.1), 0, (h - t) / 2)), frame))
    if rng.random() < 0.4:  # backrest
        parts.append((box((w, 0.03, 0.25), (0, d / 2, h + 0.25)), seat))
        for sx in (-1, 1):
            parts.append((box((0.04, 0.04, 0.4), (sx * (w / 2 - 0.1), d / 2, h + 0.2)), frame))
    return parts


def build_sofa(rng) -> list[Part]:
    seats, seat_w = int(rng.integers(1, 4)), rng.uniform(0.55, 0.75)
    d, base_h, arm_w = rng.uniform(0.8, 1.0), rng.uniform(0.25, 0.35), rng.uniform(0.12, 0.25)
    w = seats * seat_w + 2 * arm_w
    body, cushion, feet = colour(rng, "fabric"), colour(rng, "fabric"), colour(rng, "wood")
    parts = [(box((w, d, base_h), (0, 0, 0.05 + base_h / 2)), body)]
    back_t, back_h = rng.uniform(0.15, 0.25), rng.uniform(0.4, 0.55)
    parts.append(
        (box((w, back_t, back_h), (0, d / 2 - back_t / 2, 0.05 + base_h + back_h / 2)), body)
    )
    arm_h = rng.uniform(0.15, 0.3)
    for sx in (-1, 1):
        parts.append(
            (
                box((arm_w, d, arm_h), (sx * (w / 2 - arm_w / 2), 0, 0.05 + base_h + arm_h / 2)),
                body,
            )
        )
        for sy in (-1, 1):
            parts.append(
                (cyl(0.025, 0.0, 0.05, (sx * (w / 2 - 0.06), sy * (d / 2 - 0.06)), 12), feet)
            )
    cd, ct = d - back_t - 0.02, rng.uniform(0.1, 0.16)
    for i in range(seats):
        x = -w / 2 + arm_w + (i + 0.5) * seat_w
        parts.append(
            (box((seat_w - 0.02, cd, ct), (x, -back_t / 2, 0.05 + base_h + ct / 2)), cushion)
        )
    return parts


def build_bed(rng) -> list[Part]:
    w, length = rng.choice([0.9, 1.4, 1.6, 1.8]) + rng.uniform(-0.05, 0.05), rng.uniform(1.9, 2.2)
    frame_h, matt_h = rng.uniform(0.2, 0.35), rng.uniform(0.18, 0.28)
    frame, matt, linen = colour(rng, "wood"), colour(rng, "linen"), colour(rng, "fabric")
    parts = [(box((w, length, frame_h), (0, 0, 0.08 + frame_h / 2)), frame)]
    parts += legs(rng, w / 2, length / 2, 0.08, 0.05, frame)
    top = 0.08 + frame_h
    parts.append((box((w - 0.04, length - 0.06, matt_h), (0, -0.02, top + matt_h / 2)), matt))
    parts.append(
        (box((w - 0.02, length * 0.6, 0.03), (0, -length * 0.2, top + matt_h + 0.015)), linen)
    )
    head_h = rng.uniform(0.5, 0.9)
    parts.append(
        (box((w + 0.04, 0.06, top + head_h), (0, length / 2 + 0.03, (top + head_h) / 2)), frame)
    )
    if rng.random() < 0.5:
        parts.append(
            (box((w + 0.04, 0.05, top + 0.15), (0, -length / 2 - 0.025, (top + 0.15) / 2)), frame)
        )
    n = 1 if w < 1.2 else 2
    for i in range(n):
        x = (i - (n - 1) / 2) * w / 2
        parts.append(
            (capsule(w / n * 0.8, 0.07, (x, length / 2 - 0.25, top + matt_h + 0.07), "x"), matt)
        )
    return parts


def build_shelf(rng) -> list[Part]:
    w, d, h = rng.uniform(0.6, 1.2), rng.uniform(0.25, 0.4), rng.uniform(0.8, 2.0)
    t, n = rng.uniform(0.018, 0.03), int(rng.integers(2, 7))
    board, side = colour(rng, "wood"), colour(rng, rng.choice(["wood", "metal"]))
    parts = [(box((t, d, h), (sx * (w / 2 - t / 2), 0, h / 2)), side) for sx in (-1, 1)]
    for i in range(n + 1):
        parts.append((box((w - 2 * t, d, t), (0, 0, 0.05 + (h - 0.05 - t) * i / n + t / 2)), board))
    if rng.random() < 0.6:
        parts.append((box((w, 0.01, h), (0, d / 2 - 0.005, h / 2)), board))
    return parts


def build_cabinet(rng) -> list[Part]:
    w, d, h = rng.uniform(0.4, 1.2), rng.uniform(0.35, 0.6), rng.uniform(0.5, 1.9)
    body, front, handle = (
        colour(rng, "wood"),
        colour(rng, rng.choice(["wood", "ceramic"])),
        colour(rng, "metal"),
    )
    plinth = rng.uniform(0.04, 0.1)
    parts = [(box((w, d, h - plinth), (0, 0, plinth + (h - plinth) / 2)), body)]
    parts.append((box((w - 0.04, d - 0.04, plinth), (0, 0, plinth / 2)), body))
    doors = int(rng.integers(1, 3)) if rng.random() < 0.5 else 0
    if doors:
        dw = (w - 0.02) / doors
        for i in range(doors):
            x = -w / 2 + 0.01 + (i + 0.5) * dw
            parts.append(
                (
                    box(
                        (dw - 0.01, 0.02, h - plinth - 0.03),
                        (x, -d / 2 - 0.01, plinth + (h - plinth) / 2),
                    ),
                    front,
                )
            )
            hx = x + (dw / 2 - 0.05) * (1 if i % 2 == 0 else -1)
            parts.append(
                (
                    box((0.02, 0.025, 0.12), (hx, -d / 2 - 0.03, plinth + (h - plinth) * 0.55)),
                    handle,
                )
            )
    else:
        n = int(rng.integers(2, 6))
        dh = (h - plinth - 0.02) / n
        for i in range(n):
            z = plinth + 0.01 + (i + 0.5) * dh
            parts.append((box((w - 0.03, 0.02, dh - 0.015), (0, -d / 2 - 0.01, z)), front))
            parts.append((box((w * 0.3, 0.025, 0.02), (0, -d / 2 - 0.03, z)), handle))
    return parts


def build_lamp(rng) -> list[Part]:
    floor = rng.random() < 0.5
    h = rng.uniform(1.3, 1.8) if floor else rng.uniform(0.35, 0.6)
    base_r, shade_h = h * rng.uniform(0.1, 0.15), h * rng.uniform(0.15, 0.25)
    metal, shade = colour(rng, "metal"), colour(rng, rng.choice(["linen", "paper", "fabric"]))
    parts = [(cyl(base_r, 0.0, 0.03, sections=32), metal)]
    parts.append((cyl(rng.uniform(0.008, 0.015), 0.03, h - shade_h * 0.6, sections=12), metal))
    r_top, r_bot = shade_h * rng.uniform(0.35, 0.7), shade_h * rng.uniform(0.7, 1.1)
    z0, z1, wall = h - shade_h, h, 0.006
    loop = [(r_bot, z0), (r_top, z1), (r_top - wall, z1), (r_bot - wall, z0), (r_bot, z0)]
    parts.append((revolve(loop, 40), shade))
    parts.append(
        (sphere(min(r_top, r_bot) * 0.3, (0, 0, z0 + shade_h * 0.35)), colour(rng, "linen"))
    )
    return parts


__all__ = [
    "build_bed",
    "build_bench",
    "build_cabinet",
    "build_chair",
    "build_desk",
    "build_lamp",
    "build_shelf",
    "build_sofa",
    "build_stool",
    "build_table",
]
