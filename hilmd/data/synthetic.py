"""A synthetic driving benchmark written in the raw DRAMA layout (DESIGN §4).

``python -m hilmd.data.synthetic --out RAW --clips N --seed S [--width W --height H --frames F]``

writes, exactly like the DRAMA release (``shared/data/README.md``):

* ``RAW/integrated_output_v2.json`` -- a list of records with DRAMA's raw keys (``s3_fileUrl``,
  ``s3_instructionReference``, ``Risk``, ``Caption``, ``geometry``, ``Agent-classifier``,
  ``Intention of Ego-vehicle``, ``Suggestions (to the ego car)``) and raw-looking values: the risk
  box as 4 corner points in keyframe pixels, point 0 = (x_min, y_max), some values as strings and
  some corner lists reordered, boxes of objects that leave the image not clipped; free-text
  captions with articles, capitals and punctuation, which the builder cleans.
* ``RAW/combined/<seq>/<frameno>/frame_<frameno>.png`` -- the keyframe (the clip's last frame) at
  full resolution;
* ``RAW/combined/<seq>/<frameno>/movie.gif`` -- the clip (``--frames`` frames over
  ``--duration`` seconds) at half resolution (``--video-format avi`` writes an MJPG ``movie.avi``
  instead; both are read back by OpenCV);
* ``RAW/synthetic_scenes.jsonl`` -- not part of DRAMA: one JSON line per record, in file order,
  with the scene behind it: ``index``, ``image_id``, ``scenario``, ``dt`` (s between frames),
  ``ego`` (``past``: ego BEV positions at the clip's frames, ``future``: 6 waypoints at 0.5 s
  steps over 3 s, both in metres in the ego frame at the keyframe, x right, y forward;
  ``speed``: m/s at the keyframe), and ``agents`` (kind, subtype, colour, ``risk``, ``motion``,
  per-frame boxes in keyframe pixels ``boxes`` and world positions ``world``). The trajectory QA
  task and the tests read it.

The scenes (what each of the paper's findings needs, DESIGN §4):

* a perspective road seen from the ego car (pinhole camera 1.5 m above the road), 2-4 lanes with
  dashed markings fixed in the world (so ego speed shows as their motion), sidewalks, buildings
  that give parallax; a side road on the right where the ego turns right;
* 3-8 agents of several kinds (sedans / hatchbacks / SUVs / coupes, vans, trucks, buses,
  pedestrians, cyclists, cones, traffic lights) and colours, drawn back to front;
* exactly one risk object, told apart from a *look-alike distractor* (same kind, subtype and
  colour) by how it moves: a pedestrian crossing into the ego lane vs one standing at the mirrored
  kerb position; a car cutting in vs one keeping the other adjacent lane at the mirrored offset;
  a lead vehicle braking vs pulling away (each with a look-alike in the next lane doing the
  opposite); plus infrastructure risks (red light, cones) and blocking / slow objects;
* sizes from a couple of pixels (far cones, lights, pedestrians at 40-70 m) to most of the frame
  (near trucks), the distance at the keyframe drawn log-uniformly;
* objects move enough: every clip is re-drawn (same generator, deterministic) until the risk
  object's first-frame box has IoU below ``max_iou`` (0.5) with its last-frame box, the risk box
  is at least 2 px and at most half hidden by nearer objects;
* the caption (risk sentence + intention + suggestion) is a near-deterministic function of the
  scene: crossing pedestrian -> give way (halt when close), cut-in / braking lead -> halt, lead
  pulling away -> track the vehicle in front, cones / parked van in the lane -> move to the left and
  navigate around, ego stopped behind a lead starting at green -> begin to drive, ...; the ego's
  future trajectory follows the suggestion (stop, follow, change lane, turn right, accelerate).

Deterministic per seed: clip ``i`` draws from ``numpy.random.default_rng([seed, i])`` only.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

S3_PREFIX = "https://s3-us-west-2.amazonaws.com/hrius.scaleapi/data/drama/combined"
LANE_W = 3.5
CAM_H = 1.5
SHIFT = 4  # sub-pixel bits for OpenCV drawing
ONE = 1 << SHIFT

# raw DRAMA answers (the builder maps them to ROLISP phrases, shared/data/README.md)
RAW_STRAIGHT, RAW_RIGHT, RAW_LEFT = "Straight", "Turn right", "Turn left"
RAW_STOP = "(must) Stop"
RAW_CAUTIOUS = "be aware or cautious (of the important object, in case it might effect in future but no direct influence)"
RAW_MANOEUVRE = "Carefully manoeuvre (around the important object)"
RAW_SLOW = "Slow down"
RAW_FOLLOW = "Follow the vehicle ahead"
RAW_YIELD = "Yield"
RAW_START = "Start moving"
RAW_ACCEL = "Accelerate"

COLORS = {  # BGR
    "red": (40, 40, 200), "blue": (170, 80, 30), "white": (235, 235, 235), "black": (35, 35, 35),
    "silver": (195, 195, 190), "gray": (125, 125, 125), "green": (60, 140, 40),
    "yellow": (40, 205, 230), "orange": (30, 130, 240), "brown": (40, 75, 120),
}
SHIRTS = ["red", "blue", "white", "black", "green", "yellow", "orange", "gray"]
CAR_TYPES = ["sedan", "hatchback", "SUV", "coupe"]
# kind -> (width, height) in metres, as seen from behind
SIZES = {"car": (1.8, 1.5), "van": (2.0, 2.2), "truck": (2.5, 3.4), "bus": (2.6, 3.2),
         "pedestrian": (0.55, 1.75), "cyclist": (0.6, 1.75), "cone": (0.35, 0.7),
         "traffic light": (0.35, 1.0)}
VEHICLES = ["car", "car", "car", "van", "truck", "bus"]


@dataclass
class Agent:
    kind: str
    color: str
    x0: float  # world X (m, right of the ego lane centre) at t = 0 (the keyframe)
    z0: float  # world Z (m ahead of the ego's keyframe position)
    vx: float = 0.0
    vz: float = 0.0
    az: float = 0.0
    subtype: str = ""
    risk: bool = False
    motion: str = "static"
    side_view: bool = False  # walking / riding across the road
    light: str = "red"  # traffic light state
    pole_h: float = 4.0

    def pos(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.x0 + self.vx * t, self.z0 + self.vz * t + 0.5 * self.az * t * t

    def size(self) -> tuple[float, float]:
        w, h = SIZES[self.kind]
        if self.kind == "cyclist" and self.side_view:
            w = 1.7
        if self.kind == "car" and self.subtype == "SUV":
            h = 1.75
        return w, h


@dataclass
class Scene:
    scenario: str
    agents: list[Agent]
    risk_sentence: str
    agent_class: str
    intention: str
    suggestion: str
    ego_v: float  # ego speed over the clip (m/s)
    ego_acc: float = 0.0  # ego acceleration over the clip
    future: str = "keep"  # keep | stop | follow | left | right | accel
    lanes_left: int = 1
    lanes_right: int = 1
    side_road: bool = False
    buildings: list = field(default_factory=list)


# ------------------------------------------------------------------------------------------
# scene sampling
# ------------------------------------------------------------------------------------------
def _article(word: str) -> str:
    return "an" if word[0].lower() in "aeiou" else "a"


def _vehicle(rng, kind=None, color=None, subtype=None):
    kind = kind or str(rng.choice(VEHICLES))
    color = color or str(rng.choice(list(COLORS)))
    if subtype is None:
        subtype = str(rng.choice(CAR_TYPES)) if kind == "car" else kind
    return kind, color, subtype


def _logu(rng, lo, hi):
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _name(color, subtype):
    return f"{color} {subtype}"


SCENARIOS = {  # name -> sampling weight
    "ped_cross": 0.13, "cyclist_cross": 0.06, "cut_in": 0.13, "lead_brake": 0.12, "lead_away": 0.13,
    "stopped_red": 0.08, "red_light": 0.07, "cones": 0.08, "parked_block": 0.06, "ped_along": 0.06,
    "right_turn_ped": 0.035, "start_green": 0.035, "speed_up": 0.015, "cyclist_ahead": 0.025,
}


def sample_scene(rng: np.random.Generator, duration: float) -> Scene:
    names = list(SCENARIOS)
    p = np.array([SCENARIOS[n] for n in names])
    name = str(rng.choice(names, p=p / p.sum()))
    T = duration
    ll, lr = int(rng.integers(1, 3)), int(rng.integers(1, 3))
    if name in ("cut_in", "ped_cross", "cyclist_cross", "ped_along"):
        lr = ll  # a symmetric road: the look-alike stands at the mirrored position of the risk object
    v = float(rng.uniform(6.0, 12.0))
    agents: list[Agent] = []
    side = float(rng.choice([-1.0, 1.0]))
    road_r, road_l = (lr + 0.5) * LANE_W, -(ll + 0.5) * LANE_W
    kerb = {1.0: road_r, -1.0: road_l}
    intention, suggestion, future, acc, side_road = RAW_STRAIGHT, RAW_CAUTIOUS, "keep", 0.0, False

    if name in ("ped_cross", "cyclist_cross"):
        kind = "pedestrian" if name == "ped_cross" else "cyclist"
        color = str(rng.choice(SHIRTS))
        d = _logu(rng, 6.0, 45.0)
        speed = float(rng.uniform(1.2, 1.8)) if kind == "pedestrian" else float(rng.uniform(3.0, 4.5))
        # at the keyframe it has just stepped off the kerb: x = kerb - 0.6 (inside the road)
        # (or, when that is outside the camera's field of view, as far in as needed to be seen)
        x_end = side * min(abs(kerb[side]) - 0.6, 0.45 * d)
        agents.append(Agent(kind, color, x_end, d, vx=-side * speed, risk=True, motion="crossing",
                            side_view=True, subtype=kind))
        # look-alike standing (or waiting with its bike) at the mirrored kerb position
        agents.append(Agent(kind, color, -side * min(abs(kerb[-side]) - 0.6, 0.45 * d), d * float(rng.uniform(0.9, 1.1)),
                            motion="standing", side_view=True, subtype=kind))
        who = f"pedestrian wearing {color} shirt" if kind == "pedestrian" else f"cyclist wearing {color} shirt"
        sentence = f"There is a {who} crossing the road in front of the ego car."
        close = d < 12.0
        suggestion, future = (RAW_SLOW, "stop") if close else (RAW_YIELD, "stop")
        acc = -1.0
        cls = "Pedestrian" if kind == "pedestrian" else "Cyclist"
    elif name == "cut_in":
        kind, color, sub = _vehicle(rng, kind=str(rng.choice(["car", "car", "van"])))
        d = _logu(rng, 6.0, 40.0)
        vz = v + float(rng.uniform(-1.0, 1.5))
        lat = float(rng.uniform(0.9, 1.4))  # m/s towards the ego lane
        x_end = side * (LANE_W - 0.9)  # at the keyframe: the inner half of its lane
        agents.append(Agent(kind, color, x_end, d, vx=-side * lat, vz=vz, risk=True, motion="cutting_in",
                            subtype=sub))
        agents.append(Agent(kind, color, -side * (LANE_W - 0.9), d * float(rng.uniform(0.85, 1.15)), vz=vz,
                            motion="keeping_lane", subtype=sub))
        sentence = f"There is {_article(color)} {_name(color, sub)} cutting into the ego lane."
        suggestion, future, cls = RAW_SLOW, "stop", "Vehicle"
    elif name in ("lead_brake", "lead_away", "speed_up"):
        kind, color, sub = _vehicle(rng)
        if name == "speed_up":
            v = float(rng.uniform(3.0, 5.0))
        d = _logu(rng, 5.0, 45.0) if name != "speed_up" else float(rng.uniform(15.0, 35.0))
        # relative motion proportional to the distance, so that the box changes clearly
        rel = d * float(rng.uniform(0.35, 0.6)) / T  # m/s, mean |relative speed| over the clip
        if name == "lead_brake":
            az = -float(rng.uniform(2.0, 4.0))
            vz0 = v - rel + 0.5 * az * T  # speed at t=0 (mean relative speed over the clip: -rel)
            vz0 = max(vz0, 0.0)
            motion, sentence = "braking", f"There is {_article(color)} {_name(color, sub)} slowing down in the ego lane."
            suggestion, future = RAW_SLOW, "stop"
            dist_motion = ("pulling_away", v + rel, 0.0)
        else:
            az = float(rng.uniform(0.5, 1.5))
            vz0 = v + rel + 0.5 * az * T
            motion = "pulling_away"
            if name == "lead_away":
                sentence = f"There is {_article(color)} {_name(color, sub)} driving away from the ego car in the ego lane."
                suggestion, future = RAW_FOLLOW, "follow"
            else:
                sentence = f"There is {_article(color)} {_name(color, sub)} accelerating away in front of the ego car."
                suggestion, future = RAW_ACCEL, "accel"
            dist_motion = ("slowing", max(v - rel, 0.0), 0.0)
        agents.append(Agent(kind, color, float(rng.uniform(-0.3, 0.3)), d, vz=vz0, az=az, risk=True,
                            motion=motion, subtype=sub))
        s2 = side if (side > 0 and lr) or (side < 0 and ll) else -side
        agents.append(Agent(kind, color, s2 * LANE_W + float(rng.uniform(-0.3, 0.3)), d * float(rng.uniform(0.8, 1.2)),
                            vz=dist_motion[1], motion=dist_motion[0], subtype=sub))
        cls = "Vehicle"
    elif name in ("stopped_red", "start_green"):
        kind, color, sub = _vehicle(rng)
        if name == "stopped_red":
            d = _logu(rng, 6.0, 40.0)
            agents.append(Agent(kind, color, float(rng.uniform(-0.3, 0.3)), d, risk=True, motion="stopped",
                                subtype=sub))
            sentence = (f"There is {_article(color)} {_name(color, sub)} stopped in front of the ego car "
                        f"because of red traffic light.")
            suggestion, future = (RAW_SLOW, "stop") if d < 15 else (RAW_CAUTIOUS, "stop")
            acc = -1.5
            light = "red"
            lz = d + float(rng.uniform(8, 14))
        else:
            v = 0.0
            d = float(rng.uniform(5.0, 10.0))
            az = float(rng.uniform(2.0, 3.0))
            agents.append(Agent(kind, color, float(rng.uniform(-0.3, 0.3)), d, vz=az * T, az=az, risk=True,
                                motion="starting", subtype=sub))
            sentence = (f"There is {_article(color)} {_name(color, sub)} starting to move in front of the ego car "
                        f"because of green traffic light.")
            suggestion, future, light = RAW_START, "accel", "green"
            lz = d + float(rng.uniform(8, 14))
        agents.append(Agent("traffic light", light, road_r + 0.8, lz, light=light, subtype="traffic light",
                            motion="static"))
        # a look-alike parked at the kerb
        agents.append(Agent(kind, color, road_r - 1.0 if lr else road_l + 1.0, d * float(rng.uniform(0.6, 1.4)),
                            motion="parked", subtype=sub))
        cls = "Vehicle"
    elif name == "red_light":
        d = _logu(rng, 15.0, 70.0)
        x = road_r + 0.8 if side > 0 else road_l - 0.8
        agents.append(Agent("traffic light", "red", x, d, light="red", risk=True, subtype="traffic light",
                            pole_h=float(rng.uniform(3.5, 5.0))))
        # look-alike lights further away (of the next junction), green
        agents.append(Agent("traffic light", "green", -x, d + float(rng.uniform(25, 40)), light="green",
                            subtype="traffic light", pole_h=4.0))
        sentence = "There is a red traffic light in front of the ego car."
        suggestion, future, acc, cls = RAW_STOP, "stop", -1.5, "Infrastructure"
        if rng.random() < 0.5:  # a vehicle waiting at the light in the next lane
            kind, color, sub = _vehicle(rng)
            agents.append(Agent(kind, color, -side * LANE_W, d - 2.0, motion="stopped", subtype=sub))
    elif name == "cones":
        d = _logu(rng, 8.0, 45.0)
        n = int(rng.integers(3, 6))
        x0 = float(rng.uniform(-0.5, 0.8))
        for k in range(n):  # a row across the ego lane; the first cone carries the risk flag
            agents.append(Agent("cone", "orange", x0 + 0.7 * k - 0.7 * (n - 1) / 2, d + 0.4 * k, risk=(k == 0),
                                motion="static", subtype="cone"))
        for _k in range(2):  # look-alike cones on the sidewalk
            agents.append(Agent("cone", "orange", kerb[side] + side * float(rng.uniform(0.5, 2.0)),
                                d * float(rng.uniform(0.6, 1.5)), subtype="cone"))
        sentence = "There is a row of traffic cones in front of the ego car."
        intention, suggestion, future, cls = RAW_LEFT, RAW_MANOEUVRE, "left", "Infrastructure"
    elif name in ("parked_block", "cyclist_ahead"):
        if name == "parked_block":
            kind, color, sub = _vehicle(rng, kind=str(rng.choice(["van", "truck", "car"])))
            d = _logu(rng, 7.0, 45.0)
            agents.append(Agent(kind, color, float(rng.uniform(0.3, 1.0)), d, risk=True, motion="stopped",
                                subtype=sub))
            agents.append(Agent(kind, color, road_r - 1.0, d * float(rng.uniform(0.6, 1.5)), motion="parked",
                                subtype=sub))
            sentence = f"There is a parked {_name(color, sub)} blocking the ego lane."
            cls = "Vehicle"
        else:
            color = str(rng.choice(SHIRTS))
            d = _logu(rng, 6.0, 35.0)
            agents.append(Agent("cyclist", color, float(rng.uniform(-0.2, 0.6)), d, vz=float(rng.uniform(2.0, 3.5)),
                                risk=True, motion="riding_ahead", subtype="cyclist"))
            agents.append(Agent("cyclist", color, kerb[side] + side * 1.0, d * float(rng.uniform(0.7, 1.3)),
                                motion="standing", subtype="cyclist"))
            sentence = f"There is a cyclist wearing {color} shirt riding slowly in the ego lane."
            cls = "Cyclist"
        intention, suggestion, future = RAW_LEFT, RAW_MANOEUVRE, "left"
    elif name == "ped_along":
        color = str(rng.choice(SHIRTS))
        d = _logu(rng, 6.0, 40.0)
        agents.append(Agent("pedestrian", color, kerb[side] - side * 0.4, d, vz=-float(rng.uniform(1.2, 1.8)),
                            risk=True, motion="walking_along", subtype="pedestrian"))
        agents.append(Agent("pedestrian", color, kerb[-side] + side * 0.8, d * float(rng.uniform(0.8, 1.2)),
                            motion="standing", subtype="pedestrian"))
        where = "right" if side > 0 else "left"
        sentence = (f"There is a pedestrian wearing {color} shirt walking on the {where} side of the road "
                    f"towards the ego car.")
        suggestion, future, cls = RAW_CAUTIOUS, "keep", "Pedestrian"
    elif name == "right_turn_ped":
        color = str(rng.choice(SHIRTS))
        v = float(rng.uniform(4.0, 6.0))
        d = float(rng.uniform(10.0, 22.0))
        side_road = True
        # crossing the side road along the kerb line of the main road, towards the ego's path
        agents.append(Agent("pedestrian", color, road_r + 4.0, d + 4.0, vz=-float(rng.uniform(1.2, 1.8)),
                            risk=True, motion="crossing", subtype="pedestrian"))
        agents.append(Agent("pedestrian", color, road_l - 1.2, d + float(rng.uniform(-3, 3)), motion="standing",
                            subtype="pedestrian"))
        sentence = f"There is a pedestrian wearing {color} shirt crossing the street on the right side."
        intention, suggestion, future, cls = RAW_RIGHT, RAW_YIELD, "right", "Pedestrian"
        acc = -1.0
    else:  # pragma: no cover
        raise AssertionError(name)

    # background agents (harmless): parked / kerbside vehicles, pedestrians on the sidewalk, cones, lights
    n_extra = int(rng.integers(1, 5))
    for _ in range(n_extra):
        r = rng.random()
        z = _logu(rng, 8.0, 80.0)
        s = float(rng.choice([-1.0, 1.0]))
        if r < 0.4:
            kind, color, sub = _vehicle(rng)
            lanes = ([k for k in range(-ll, 0)] + [k for k in range(1, lr + 1)]) or [0]
            lane = int(rng.choice(lanes))
            agents.append(Agent(kind, color, lane * LANE_W + float(rng.uniform(-0.3, 0.3)), z + 10,
                                vz=v + float(rng.uniform(-1, 2)), motion="traffic", subtype=sub))
        elif r < 0.7:
            agents.append(Agent("pedestrian", str(rng.choice(SHIRTS)), kerb[s] + s * float(rng.uniform(1.0, 2.5)), z,
                                vz=float(rng.choice([0.0, 1.3, -1.3])), motion="sidewalk", subtype="pedestrian"))
        elif r < 0.85:
            agents.append(Agent("cone", "orange", kerb[s] + s * float(rng.uniform(0.3, 1.5)), z, subtype="cone"))
        else:
            agents.append(Agent("traffic light", str(rng.choice(["green", "red", "yellow"])),
                                kerb[s] + s * 0.8, z + 20, light="green", subtype="traffic light"))
    agents = agents[:8]
    buildings = []
    for s in (-1.0, 1.0):
        z = float(rng.uniform(-10, 10))
        while z < 160:
            w = float(rng.uniform(8, 25))
            buildings.append((s, float(rng.uniform(3, 10)), z, w, float(rng.uniform(5, 22)),
                              tuple(int(c) for c in rng.integers(70, 200, 3))))
            z += w + float(rng.uniform(2, 12))
    return Scene(name, agents, sentence, cls, intention, suggestion, v, acc, future, ll, lr, side_road, buildings)


# ------------------------------------------------------------------------------------------
# ego motion
# ------------------------------------------------------------------------------------------
def ego_poses(scene: Scene, t: np.ndarray) -> np.ndarray:
    """Ego (x, z, yaw) at times t (s, 0 = keyframe), world frame; z(0) = 0, x(0) ~ 0."""
    dt = 0.02
    t0 = min(float(t.min()), 0.0)
    grid = np.arange(t0, max(float(t.max()), 3.0) + dt, dt)
    v = np.empty_like(grid)
    yaw_rate = np.zeros_like(grid)
    lat = np.zeros_like(grid)
    past = grid <= 0
    v[past] = scene.ego_v + scene.ego_acc * grid[past]  # grid<0: earlier speed
    v[past] = np.maximum(v[past], 0.0)
    vk = max(scene.ego_v, 0.0)
    fut = ~past
    tf = grid[fut]
    if scene.future == "stop":
        a = max(vk * vk / (2 * max(5.0, 0.5 * vk * 3.0)), 1.0)
        v[fut] = np.maximum(vk - a * tf, 0.0)
    elif scene.future == "accel":
        v[fut] = vk + 1.8 * tf
    elif scene.future == "follow":
        v[fut] = vk + 0.5 * tf
    else:
        v[fut] = vk
    if scene.future == "left":
        # lane change to the left lane, started during the clip
        s = np.clip((grid - t0 * 0.5) / (3.0 - t0 * 0.5), 0, 1)
        lat = -LANE_W * (3 * s**2 - 2 * s**3)
    if scene.future == "right":
        yaw_rate[past] = math.radians(2.5)
        yaw_rate[fut] = math.radians(22.0)
    yaw = np.cumsum(yaw_rate) * dt
    x = np.cumsum(v * np.sin(yaw)) * dt + lat
    z = np.cumsum(v * np.cos(yaw)) * dt
    i0 = int(np.argmin(np.abs(grid)))
    x, z, yaw0 = x - x[i0] + lat[i0], z - z[i0], yaw
    return np.stack([np.interp(t, grid, x), np.interp(t, grid, z), np.interp(t, grid, yaw0)], axis=-1)


def to_ego_frame(poses: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """World (x, z) of poses into the BEV frame of the ref pose: x right, y forward."""
    dx, dz = poses[:, 0] - ref[0], poses[:, 1] - ref[1]
    c, s = math.cos(ref[2]), math.sin(ref[2])
    return np.stack([dx * c - dz * s, dx * s + dz * c], axis=-1)


# ------------------------------------------------------------------------------------------
# rendering
# ------------------------------------------------------------------------------------------
class Camera:
    def __init__(self, width: int, height: int, pose, horizon: float):
        self.w, self.h = width, height
        self.f = 0.85 * width
        self.cx = width / 2
        self.cy = horizon
        self.ex, self.ez, self.yaw = (float(v) for v in pose)
        self.c, self.s = math.cos(self.yaw), math.sin(self.yaw)

    def cam(self, X, Z):
        dx, dz = np.asarray(X, float) - self.ex, np.asarray(Z, float) - self.ez
        return dx * self.c - dz * self.s, dx * self.s + dz * self.c

    def project(self, X, Z, Y=0.0):
        xc, zc = self.cam(X, Z)
        zc = np.maximum(zc, 1e-3)
        return self.cx + self.f * xc / zc, self.cy + self.f * (CAM_H - np.asarray(Y, float)) / zc, zc


def _clip_poly(xc: np.ndarray, zc: np.ndarray, near: float = 0.5):
    """Sutherland-Hodgman clip of a ground polygon (camera coords) against zc >= near."""
    out = []
    n = len(xc)
    for i in range(n):
        a, b = (xc[i], zc[i]), (xc[(i + 1) % n], zc[(i + 1) % n])
        ina, inb = a[1] >= near, b[1] >= near
        if ina:
            out.append(a)
        if ina != inb:
            r = (near - a[1]) / (b[1] - a[1])
            out.append((a[0] + r * (b[0] - a[0]), near))
    return np.array(out) if out else None


def _ground_poly(img, cam: Camera, X, Z, color):
    xc, zc = cam.cam(X, Z)
    p = _clip_poly(xc, zc)
    if p is None or len(p) < 3:
        return
    u = cam.cx + cam.f * p[:, 0] / p[:, 1]
    v = cam.cy + cam.f * CAM_H / p[:, 1]
    pts = np.clip(np.stack([u, v], -1), -1e5, 1e5)
    cv2.fillPoly(img, [np.round(pts * ONE).astype(np.int32)], color, cv2.LINE_AA, SHIFT)


def _rect(img, x1, y1, x2, y2, color):
    pts = np.array([[x1, y1], [x2, y1], [x2, y2], [x1, y2]], dtype=float)
    pts = np.clip(pts, -1e5, 1e5)
    cv2.fillPoly(img, [np.round(pts * ONE).astype(np.int32)], color, cv2.LINE_AA, SHIFT)


def _circle(img, cx, cy, r, color):
    if r <= 0.3:
        return
    cv2.circle(img, (int(round(cx * ONE)), int(round(cy * ONE))), int(round(r * ONE)), color, -1, cv2.LINE_AA, SHIFT)


def _shade(color, k):
    return tuple(int(min(255, max(0, c * k))) for c in color)


def draw_agent(img, a: Agent, box, phase: float):
    x1, y1, x2, y2 = box
    w, h = x2 - x1, y2 - y1
    col = COLORS.get(a.color, (128, 128, 128))
    if w < 2.5 and a.kind not in ("traffic light",):
        _rect(img, x1, y1, x2, y2, col)
        return
    if a.kind in ("car", "van"):
        cab = 0.45 if a.kind == "car" else 0.15
        _rect(img, x1, y1 + cab * h, x2, y2 - 0.12 * h, col)
        if a.kind == "car":
            pts = np.array([[x1 + 0.12 * w, y1 + cab * h], [x1 + 0.25 * w, y1], [x2 - 0.25 * w, y1], [x2 - 0.12 * w, y1 + cab * h]])
            cv2.fillPoly(img, [np.round(pts * ONE).astype(np.int32)], col, cv2.LINE_AA, SHIFT)
            _rect(img, x1 + 0.25 * w, y1 + 0.08 * h, x2 - 0.25 * w, y1 + cab * h, (60, 50, 40))
        else:
            _rect(img, x1, y1, x2, y1 + 0.2 * h, col)
            _rect(img, x1 + 0.1 * w, y1 + 0.06 * h, x2 - 0.1 * w, y1 + 0.35 * h, (60, 50, 40))
        _rect(img, x1 + 0.05 * w, y2 - 0.45 * h, x1 + 0.2 * w, y2 - 0.35 * h, (20, 20, 210))
        _rect(img, x2 - 0.2 * w, y2 - 0.45 * h, x2 - 0.05 * w, y2 - 0.35 * h, (20, 20, 210))
        _rect(img, x1 + 0.05 * w, y2 - 0.14 * h, x1 + 0.25 * w, y2, (20, 20, 20))
        _rect(img, x2 - 0.25 * w, y2 - 0.14 * h, x2 - 0.05 * w, y2, (20, 20, 20))
    elif a.kind == "truck":
        _rect(img, x1, y1, x2, y2 - 0.15 * h, col)
        _rect(img, x1 + 0.04 * w, y1 + 0.04 * h, x2 - 0.04 * w, y2 - 0.2 * h, _shade(col, 0.85))
        _rect(img, x1 + 0.1 * w, y2 - 0.15 * h, x2 - 0.1 * w, y2 - 0.08 * h, (40, 40, 40))
        _rect(img, x1, y2 - 0.1 * h, x1 + 0.25 * w, y2, (20, 20, 20))
        _rect(img, x2 - 0.25 * w, y2 - 0.1 * h, x2, y2, (20, 20, 20))
    elif a.kind == "bus":
        _rect(img, x1, y1, x2, y2 - 0.08 * h, col)
        _rect(img, x1 + 0.06 * w, y1 + 0.08 * h, x2 - 0.06 * w, y1 + 0.45 * h, (70, 55, 40))
        _rect(img, x1 + 0.3 * w, y1 + 0.02 * h, x2 - 0.3 * w, y1 + 0.07 * h, (40, 200, 250))
        _rect(img, x1 + 0.05 * w, y2 - 0.08 * h, x1 + 0.22 * w, y2, (20, 20, 20))
        _rect(img, x2 - 0.22 * w, y2 - 0.08 * h, x2 - 0.05 * w, y2, (20, 20, 20))
    elif a.kind == "pedestrian":
        cx = (x1 + x2) / 2
        _circle(img, cx, y1 + 0.07 * h, 0.07 * h, (150, 180, 215))
        _rect(img, x1 + 0.1 * w, y1 + 0.14 * h, x2 - 0.1 * w, y1 + 0.55 * h, col)
        swing = 0.25 * w * math.sin(phase) if a.motion in ("crossing", "walking_along", "sidewalk") else 0.0
        _rect(img, cx - 0.3 * w + swing, y1 + 0.55 * h, cx - 0.02 * w + swing, y2, (60, 40, 30))
        _rect(img, cx + 0.02 * w - swing, y1 + 0.55 * h, cx + 0.3 * w - swing, y2, (60, 40, 30))
    elif a.kind == "cyclist":
        cx = (x1 + x2) / 2
        if a.side_view:
            r = 0.19 * h
            _circle(img, x1 + r, y2 - r, r, (25, 25, 25))
            _circle(img, x2 - r, y2 - r, r, (25, 25, 25))
            _circle(img, x1 + r, y2 - r, 0.6 * r, (150, 150, 150))
            _circle(img, x2 - r, y2 - r, 0.6 * r, (150, 150, 150))
            _rect(img, cx - 0.12 * w, y1 + 0.12 * h, cx + 0.12 * w, y1 + 0.6 * h, col)
        else:
            _rect(img, cx - 0.12 * w, y2 - 0.4 * h, cx + 0.12 * w, y2, (25, 25, 25))
            _rect(img, x1 + 0.1 * w, y1 + 0.14 * h, x2 - 0.1 * w, y1 + 0.6 * h, col)
        _circle(img, cx, y1 + 0.07 * h, 0.07 * h, (150, 180, 215))
    elif a.kind == "cone":
        pts = np.array([[(x1 + x2) / 2, y1], [x2, y2], [x1, y2]])
        cv2.fillPoly(img, [np.round(pts * ONE).astype(np.int32)], col, cv2.LINE_AA, SHIFT)
        _rect(img, x1 + 0.3 * w, y1 + 0.4 * h, x2 - 0.3 * w, y1 + 0.55 * h, (240, 240, 240))
    elif a.kind == "traffic light":
        _rect(img, x1, y1, x2, y2, (25, 25, 25))
        lit = {"red": 0, "yellow": 1, "green": 2}[a.light]
        for k, c in enumerate([(30, 30, 255), (30, 200, 255), (60, 230, 60)]):
            cc = c if k == lit else _shade(c, 0.25)
            _circle(img, (x1 + x2) / 2, y1 + (k + 0.5) * h / 3, max(0.35 * w, 0.5), cc)


def agent_box(a: Agent, cam: Camera, t: float):
    """Pixel box (x1, y1, x2, y2) of an agent at time t, and its camera depth (<= 0 when behind)."""
    X, Z = a.pos(np.array(t))
    w, h = a.size()
    xc, zc = cam.cam(X, Z)
    zc = float(zc)
    if zc < 0.8:
        return None, zc
    u = cam.cx + cam.f * float(xc) / zc
    base = CAM_H if a.kind != "traffic light" else CAM_H - a.pole_h
    y2 = cam.cy + cam.f * base / zc
    hw = cam.f * w / 2 / zc
    y1 = y2 - cam.f * h / zc
    return (u - hw, y1, u + hw, y2), zc


def render_frame(scene: Scene, cam: Camera, base: np.ndarray, t: float, frame_idx: int):
    img = base.copy()
    ez = cam.ez
    road_l, road_r = -(scene.lanes_left + 0.5) * LANE_W, (scene.lanes_right + 0.5) * LANE_W
    zn, zf = ez - 5.0, ez + 400.0
    _ground_poly(img, cam, [road_l - 3.0, road_r + 3.0, road_r + 3.0, road_l - 3.0], [zn, zn, zf, zf], (175, 175, 170))
    _ground_poly(img, cam, [road_l, road_r, road_r, road_l], [zn, zn, zf, zf], (80, 80, 82))
    if scene.side_road:
        zs = scene.agents[0].z0 - 1.0
        _ground_poly(img, cam, [road_r, road_r + 60, road_r + 60, road_r], [zs, zs, zs + 9, zs + 9], (80, 80, 82))
        for k in range(6):  # zebra across the side road
            xs = road_r + 1.0 + 0.25 * k * 4
            _ground_poly(img, cam, [xs, xs + 0.5, xs + 0.5, xs], [zs, zs, zs + 9, zs + 9], (220, 220, 220))
    for xb in (road_l + 0.15, road_r - 0.15):
        _ground_poly(img, cam, [xb - 0.08, xb + 0.08, xb + 0.08, xb - 0.08], [zn, zn, zf, zf], (230, 230, 230))
    # dashed lane markings fixed in the world
    z0 = math.floor((ez - 2.0) / 9.0) * 9.0
    zs = np.arange(z0, ez + 150.0, 9.0)
    for k in range(-scene.lanes_left, scene.lanes_right):
        xb = (k + 0.5) * LANE_W
        for z in zs:
            _ground_poly(img, cam, [xb - 0.07, xb + 0.07, xb + 0.07, xb - 0.07], [z, z, z + 3.0, z + 3.0], (225, 225, 225))
    # buildings and agents back to front
    items = []
    for s, off, zb, wb, hb, col in scene.buildings:
        x_in = (road_r + 3.0 + off) if s > 0 else (road_l - 3.0 - off)
        xc, zc = cam.cam(x_in, zb + wb / 2)
        if zc > 2.0:
            items.append((float(zc), "b", (x_in, zb, wb, hb, col, s)))
    for i, a in enumerate(scene.agents):
        box, zc = agent_box(a, cam, t)
        if box is not None:
            items.append((zc, "a", (i, box)))
    items.sort(key=lambda it: -it[0])
    for _zc, typ, payload in items:
        if typ == "b":
            x_in, zb, wb, hb, col, s = payload
            u1, v1, _ = cam.project(x_in, zb, hb)
            u2, v2, _ = cam.project(x_in, zb + wb, hb)
            u3, v3, _ = cam.project(x_in, zb + wb, 0.0)
            u4, v4, _ = cam.project(x_in, zb, 0.0)
            pts = np.clip(np.array([[u1, v1], [u2, v2], [u3, v3], [u4, v4]], float), -1e5, 1e5)
            cv2.fillPoly(img, [np.round(pts * ONE).astype(np.int32)], col, cv2.LINE_AA, SHIFT)
        else:
            i, box = payload
            a = scene.agents[i]
            if a.kind == "traffic light":  # pole
                x1, y1, x2, y2 = box
                _u, yg, _ = cam.project(*a.pos(np.array(t)), 0.0)
                pw = max((x2 - x1) * 0.25, 0.6)
                _rect(img, (x1 + x2) / 2 - pw, y2, (x1 + x2) / 2 + pw, float(yg), (70, 70, 70))
            draw_agent(img, a, box, phase=2.0 * t * math.pi + i)
    return img


def background(width: int, height: int, horizon: float, rng) -> np.ndarray:
    img = np.empty((height, width, 3), np.uint8)
    hz = int(max(1, min(height - 1, round(horizon))))
    top = np.array([215, 170, 120], float) * rng.uniform(0.9, 1.05)
    bot = np.array([240, 225, 205], float)
    r = np.linspace(0, 1, hz)[:, None]
    img[:hz] = (top * (1 - r) + bot * r).astype(np.uint8)[:, None, :]
    img[hz:] = np.array([90, 130, 110], np.uint8)
    return img


def _iou(a, b) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    ua = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / ua if ua > 0 else 0.0


def _clipbox(b, w, h):
    return [min(max(b[0], 0), w), min(max(b[1], 0), h), min(max(b[2], 0), w), min(max(b[3], 0), h)]


def risk_box(scene: Scene, cam: Camera, t: float):
    """The risk object's box; for a row of cones the union of the row."""
    boxes = []
    for a in scene.agents:
        if a.risk or (scene.scenario == "cones" and a.kind == "cone" and a.motion == "static"
                      and abs(a.x0) < LANE_W and abs(a.z0 - scene.agents[0].z0) < 3.0):
            b, _ = agent_box(a, cam, t)
            if b is not None:
                boxes.append(b)
    if not boxes:
        return None
    bx = np.array(boxes)
    return [float(bx[:, 0].min()), float(bx[:, 1].min()), float(bx[:, 2].max()), float(bx[:, 3].max())]


@dataclass
class GenConfig:
    clips: int = 1000
    seed: int = 0
    width: int = 512
    height: int = 320
    frames: int = 6
    duration: float = 2.0
    video_format: str = "gif"  # gif | avi
    invalid_fraction: float = 0.03
    string_fraction: float = 0.2
    shuffle_fraction: float = 0.2
    max_iou: float = 0.5
    png_compression: int = 3

    @classmethod
    def from_settings(cls, settings: dict, where: str = "synthetic") -> GenConfig:
        """A config from user settings (YAML or ``--data.init_args.synthetic.clips=4000``, which
        arrives as the string '4000'): unknown keys and values of the wrong type are errors that
        name the key; numbers given as strings are converted."""
        fields = {f.name: f.type if isinstance(f.type, str) else f.type.__name__ for f in dataclasses.fields(cls)}
        unknown = sorted(set(settings) - set(fields))
        if unknown:
            raise ValueError(f"{where}: unknown setting(s) {', '.join(unknown)}; the generator's settings are "
                             f"{', '.join(fields)}")
        kinds = {"int": int, "float": float, "str": str}
        return cls(**{k: setting_value(v, kinds[fields[k]], f"{where}.{k}") for k, v in settings.items()})


def setting_value(value, kind: type, name: str):
    """``value`` as ``kind`` (int, float or str); numbers given as strings (the command line's
    ``--key=4000``) are converted, anything else of the wrong type is an error naming ``name``."""
    wrong = (isinstance(value, bool) or (kind is str and not isinstance(value, str))
             or (kind is int and isinstance(value, float) and not value.is_integer()))
    if not wrong:
        try:
            return kind(value)
        except (TypeError, ValueError):
            pass
    raise ValueError(f"{name}: expected {kind.__name__}, got {value!r}")


def make_clip(cfg: GenConfig, i: int):
    """Render clip i: frames (full resolution, BGR uint8), the raw record, the scene line."""
    rng = np.random.default_rng([cfg.seed, i])
    T = cfg.duration
    t = np.linspace(-T, 0.0, cfg.frames)
    for _attempt in range(30):
        scene = sample_scene(rng, T)
        horizon = cfg.height * float(rng.uniform(0.40, 0.46))
        poses = ego_poses(scene, np.concatenate([t, np.arange(1, 7) * 0.5]))
        cams = [Camera(cfg.width, cfg.height, poses[k], horizon) for k in range(cfg.frames)]
        rb_last = risk_box(scene, cams[-1], 0.0)
        rb_first = risk_box(scene, cams[0], float(t[0]))
        if rb_last is None:
            continue
        cb = _clipbox(rb_last, cfg.width, cfg.height)
        if cb[2] - cb[0] < 2.0 or cb[3] - cb[1] < 2.0:
            continue
        full = (rb_last[2] - rb_last[0]) * (rb_last[3] - rb_last[1])
        seen = (cb[2] - cb[0]) * (cb[3] - cb[1])
        if seen < 0.6 * full and seen < 0.25 * cfg.width * cfg.height:  # mostly outside the image
            continue
        if rb_first is not None and _iou(_clipbox(rb_first, cfg.width, cfg.height), cb) >= cfg.max_iou:
            continue
        # not more than half hidden by nearer agents at the keyframe
        ri = next(k for k, a in enumerate(scene.agents) if a.risk)
        _, zr = agent_box(scene.agents[ri], cams[-1], 0.0)
        area = (cb[2] - cb[0]) * (cb[3] - cb[1])
        mask = np.zeros((cfg.height, cfg.width), bool)
        for k, a in enumerate(scene.agents):
            if k == ri:
                continue
            b, z = agent_box(a, cams[-1], 0.0)
            if b is not None and z < zr:
                c = [int(round(v)) for v in _clipbox(b, cfg.width, cfg.height)]
                mask[c[1]:c[3], c[0]:c[2]] = True
        c = [int(round(v)) for v in cb]
        if area > 0 and mask[c[1]:c[3], c[0]:c[2]].sum() > 0.5 * area:
            continue
        break
    else:
        raise RuntimeError(f"clip {i}: no valid scene in 30 attempts (seed {cfg.seed})")
    base = background(cfg.width, cfg.height, horizon, rng)
    frames = [render_frame(scene, cams[k], base, float(t[k]), k) for k in range(cfg.frames)]

    # the raw record
    seq = f"2030-{cfg.seed % 10000:04d}-{i // 100:06d}"
    frameno = f"{i:06d}"
    rel = f"{seq}/{frameno}/frame_{frameno}.png"
    ext = "gif" if cfg.video_format == "gif" else "avi"
    x1, y1, x2, y2 = (round(v, 2) for v in rb_last)
    corners = [[x1, y2], [x1, y1], [x2, y1], [x2, y2]]
    if rng.random() < cfg.shuffle_fraction:
        corners = [corners[j] for j in rng.permutation(4)]
    if rng.random() < cfg.string_fraction:
        corners = [[str(p[0]), str(p[1])] for p in corners]
    rec = {
        "s3_fileUrl": f"{S3_PREFIX}/{rel}",
        "s3_instructionReference": f"{S3_PREFIX}/{seq}/{frameno}/movie.{ext}",
        "Risk": "Yes",
        "Caption": scene.risk_sentence,
        "geometry": corners,
        "Agent-classifier": scene.agent_class,
        "Intention of Ego-vehicle": scene.intention,
        "Suggestions (to the ego car)": scene.suggestion,
    }
    invalid = None
    if rng.random() < cfg.invalid_fraction:
        invalid = str(rng.choice(["risk_no", "caption_na", "no_geometry", "missing_keyframe"]))
        if invalid == "risk_no":
            rec.update({"Risk": "No", "Caption": "N/A", "geometry": [], "Agent-classifier": "N/A",
                        "Suggestions (to the ego car)": "N/A"})
        elif invalid == "caption_na":
            rec["Caption"] = "N/A"
        elif invalid == "no_geometry":
            rec["geometry"] = []
        # missing_keyframe: the record is complete, its files are not written
    ego_past = to_ego_frame(poses[: cfg.frames], poses[cfg.frames - 1])
    ego_future = to_ego_frame(poses[cfg.frames:], poses[cfg.frames - 1])
    agents = []
    for a in scene.agents:
        boxes, world = [], []
        for k in range(cfg.frames):
            b, _ = agent_box(a, cams[k], float(t[k]))
            boxes.append(None if b is None else [round(float(v), 2) for v in b])
            X, Z = a.pos(np.array(float(t[k])))
            world.append([round(float(X), 3), round(float(Z), 3)])
        d = asdict(a)
        agents.append({"kind": a.kind, "subtype": a.subtype, "color": a.color, "risk": a.risk,
                       "motion": a.motion, "boxes": boxes, "world": world,
                       "velocity": [d["vx"], d["vz"], d["az"]]})
    line = {
        "index": i, "image_id": "/" + rel, "scenario": scene.scenario, "invalid": invalid,
        "dt": T / (cfg.frames - 1), "intention": scene.intention, "suggestion": scene.suggestion,
        "risk_box": [round(float(v), 2) for v in rb_last],
        "risk_box_first": None if rb_first is None else [round(float(v), 2) for v in rb_first],
        "ego": {"past": np.round(ego_past, 3).tolist(), "future": np.round(ego_future, 3).tolist(),
                "future_dt": 0.5, "speed": round(scene.ego_v, 3)},
        "agents": agents,
    }
    return frames, rec, line, ext


def write_clip(root: Path, frames, rec, ext: str, cfg: GenConfig) -> None:
    rel = rec["s3_fileUrl"].split("/combined/", 1)[1]
    folder = root / "combined" / Path(rel).parent
    folder.mkdir(parents=True, exist_ok=True)
    ok = cv2.imwrite(str(root / "combined" / rel), frames[-1], [cv2.IMWRITE_PNG_COMPRESSION, cfg.png_compression])
    half = [cv2.resize(f, (cfg.width // 2, cfg.height // 2), interpolation=cv2.INTER_AREA) for f in frames]
    vid = folder / f"movie.{ext}"
    if ext == "gif":
        ok &= cv2.imwritemulti(str(vid), half)
    else:
        wr = cv2.VideoWriter(str(vid), cv2.VideoWriter_fourcc(*"MJPG"), (cfg.frames - 1) / cfg.duration,
                             (cfg.width // 2, cfg.height // 2))
        ok &= wr.isOpened()
        for f in half:
            wr.write(f)
        wr.release()
    if not ok:
        raise OSError(f"OpenCV could not write {folder}")


def generate(out: str | os.PathLike, cfg: GenConfig, progress: bool = True) -> dict:
    """Write the data set into ``out`` (atomically: into ``out.tmp-<pid>``, then renamed)."""
    from tqdm import tqdm

    if cfg.frames < 2:
        raise ValueError(f"frames must be >= 2, got {cfg.frames}")
    if cfg.video_format not in ("gif", "avi"):
        raise ValueError(f"video_format must be gif or avi, got {cfg.video_format!r}")
    out = Path(out)
    start = time.perf_counter()
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    records, lines = [], []
    for i in tqdm(range(cfg.clips), desc="synthetic clips", disable=not progress, file=sys.stderr):
        frames, rec, line, ext = make_clip(cfg, i)
        if line["invalid"] != "missing_keyframe":
            write_clip(tmp, frames, rec, ext, cfg)
        records.append(rec)
        lines.append(line)
    with open(tmp / "integrated_output_v2.json", "w") as f:
        json.dump(records, f, indent=1)
    with open(tmp / "synthetic_scenes.jsonl", "w") as f:
        for line in lines:
            f.write(json.dumps(line) + "\n")
    with open(tmp / "synthetic_config.json", "w") as f:
        json.dump(asdict(cfg), f, indent=1)
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.exists() and any(out.iterdir()):
        # generated into a non-empty folder: move our files in (never delete the user's)
        for p in tmp.iterdir():
            dst = out / p.name
            if dst.exists():
                shutil.rmtree(dst) if dst.is_dir() else dst.unlink()
            p.rename(dst)
        tmp.rmdir()
    else:
        if out.exists():
            out.rmdir()
        tmp.rename(out)
    seconds = time.perf_counter() - start
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    return {"clips": cfg.clips, "seconds": round(seconds, 2), "bytes": size, "mb": round(size / 2**20, 1),
            "invalid": sum(1 for line in lines if line["invalid"]),
            "scenarios": {k: sum(1 for line in lines if line["scenario"] == k) for k in SCENARIOS}}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m hilmd.data.synthetic", description=__doc__.split("\n")[0])
    p.add_argument("--out", required=True)
    d = GenConfig()
    p.add_argument("--clips", type=int, default=d.clips)
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--width", type=int, default=d.width)
    p.add_argument("--height", type=int, default=d.height)
    p.add_argument("--frames", type=int, default=d.frames)
    p.add_argument("--duration", type=float, default=d.duration)
    p.add_argument("--video-format", choices=["gif", "avi"], default=d.video_format)
    p.add_argument("--invalid-fraction", type=float, default=d.invalid_fraction,
                   help="records the builder must drop (Risk No, Caption N/A, empty geometry)")
    p.add_argument("--max-iou", type=float, default=d.max_iou)
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    cfg = GenConfig(clips=a.clips, seed=a.seed, width=a.width, height=a.height, frames=a.frames,
                    duration=a.duration, video_format=a.video_format, invalid_fraction=a.invalid_fraction,
                    max_iou=a.max_iou)
    info = generate(a.out, cfg, progress=not a.no_progress)
    print(json.dumps(info))
    print(f"wrote {info['clips']} clips to {a.out} in {info['seconds']} s, {info['mb']} MB", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
