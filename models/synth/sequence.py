"""People coming and going in one room over time: walk in at a door, sit down or stand about, leave.

``Simulation(rng, room, people, fps).step()`` advances ``1 / fps`` seconds and returns who is where.
Paths avoid furniture on a 0.2 m grid (A*); ``person_id`` stays with a person until they leave.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np

from models.synth import body as bd
from models.synth.body import Person
from models.synth.room import Room, Seat

CELL = 0.2  # m, path-planning grid


@dataclass
class Agent:
    pid: int
    app: bd.Appearance
    seed: int
    x: float
    y: float
    yaw: float
    speed: float
    state: str = "walk"  # walk | sit_down | sit | stand_up | idle
    goal: str = "idle"  # what to do at the end of the path: sit | idle | exit
    path: list[tuple[float, float]] = field(default_factory=list)
    seat: Seat | None = None
    timer: float = 0.0
    phase: float = 0.0
    idle_pose: bd.Pose | None = None
    sit_pose: bd.Pose | None = None
    from_xy: tuple[float, float] = (0.0, 0.0)

    def pose_rng(self) -> np.random.Generator:
        return np.random.default_rng(self.seed)


class Grid:
    """Walkable cells of the room's floor (furniture blocks them, with a body's clearance)."""

    def __init__(self, room: Room, clearance: float = 0.25) -> None:
        self.lo = room.lo[:2]
        self.nx = max(1, int((room.hi[0] - room.lo[0]) / CELL))
        self.ny = max(1, int((room.hi[1] - room.lo[1]) / CELL))
        xs = self.lo[0] + (np.arange(self.nx) + 0.5) * CELL
        ys = self.lo[1] + (np.arange(self.ny) + 0.5) * CELL
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        free = (gx > room.lo[0] + clearance) & (gx < room.hi[0] - clearance)
        free &= (gy > room.lo[1] + clearance) & (gy < room.hi[1] - clearance)
        for x0, y0, x1, y1 in room.obstacles:
            free &= ~(
                (gx > x0 - clearance) & (gx < x1 + clearance) & (gy > y0 - clearance) & (gy < y1 + clearance)
            )
        self.free = free

    def cell(self, x: float, y: float) -> tuple[int, int]:
        i = int(np.clip((x - self.lo[0]) / CELL, 0, self.nx - 1))
        j = int(np.clip((y - self.lo[1]) / CELL, 0, self.ny - 1))
        return i, j

    def centre(self, i: int, j: int) -> tuple[float, float]:
        return float(self.lo[0] + (i + 0.5) * CELL), float(self.lo[1] + (j + 0.5) * CELL)

    def path(self, start: tuple[float, float], goal: tuple[float, float]) -> list[tuple[float, float]]:
        """Waypoints (m) from ``start`` to ``goal`` around furniture (a straight line if none is found)."""
        s, g = self.cell(*start), self.cell(*goal)
        free = self.free.copy()
        free[s], free[g] = True, True
        best = {s: 0.0}
        came: dict[tuple[int, int], tuple[int, int]] = {}
        heap = [(0.0, s)]
        steps = [
            (1, 0, 1.0),
            (-1, 0, 1.0),
            (0, 1, 1.0),
            (0, -1, 1.0),
            (1, 1, 1.41),
            (1, -1, 1.41),
            (-1, 1, 1.41),
            (-1, -1, 1.41),
        ]
        found = False
        while heap:
            _, cur = heapq.heappop(heap)
            if cur == g:
                found = True
                break
            for di, dj, cost in steps:
                nxt = (cur[0] + di, cur[1] + dj)
                if not (0 <= nxt[0] < self.nx and 0 <= nxt[1] < self.ny) or not free[nxt]:
                    continue
                d = best[cur] + cost
                if d < best.get(nxt, math.inf):
                    best[nxt] = d
                    came[nxt] = cur
                    heapq.heappush(heap, (d + math.hypot(g[0] - nxt[0], g[1] - nxt[1]), nxt))
        if not found:
            return [goal]
        cells = [g]
        while cells[-1] != s:
            cells.append(came[cells[-1]])
        cells.reverse()
        pts = [self.centre(*c) for c in cells[1:-1:3]]
        return [*pts, goal]


class Simulation:
    """The people of a clip; ``step()`` moves time on by one frame."""

    def __init__(self, rng: np.random.Generator, room: Room, people: tuple[int, int], fps: float) -> None:
        self.rng = rng
        self.room = room
        self.dt = 1.0 / fps
        self.min_people, self.max_people = people
        self.grid = Grid(room)
        self.agents: list[Agent] = []
        self.next_pid = 1
        self.time = 0.0
        # a mean stay of ~25 s; arrivals keep the room between min and max
        self.arrival_rate = max(0.05, (self.min_people + self.max_people) / 2 / 25.0)
        for _ in range(
            int(
                rng.integers(
                    self.min_people, max(self.min_people, (self.min_people + self.max_people) // 2) + 1
                )
            )
        ):
            self._spawn(inside=True)

    # -- agents -----------------------------------------------------------------------------------
    def _free_spot(self) -> tuple[float, float]:
        free = np.argwhere(self.grid.free)
        if not len(free):
            return float((self.room.lo[0] + self.room.hi[0]) / 2), float(
                (self.room.lo[1] + self.room.hi[1]) / 2
            )
        i, j = free[int(self.rng.integers(len(free)))]
        return self.grid.centre(int(i), int(j))

    def _approach(self, seat: Seat) -> tuple[float, float]:
        """Where to stand before sitting down: behind the chair."""
        return seat.x - 0.55 * math.cos(seat.yaw), seat.y - 0.55 * math.sin(seat.yaw)

    def _spawn(self, inside: bool = False) -> None:
        rng = self.rng
        app = bd.sample_appearance(rng)
        seed = int(rng.integers(2**31))
        speed = float(rng.uniform(0.9, 1.4))
        free_seats = [s for s in self.room.seats if not s.taken]
        agent = Agent(self.next_pid, app, seed, 0.0, 0.0, 0.0, speed)
        self.next_pid += 1
        agent.idle_pose = bd.make_pose(
            str(rng.choice(["standing", "standing", "reaching", "bending"], p=[0.5, 0.3, 0.1, 0.1])),
            agent.pose_rng(),
        )
        agent.sit_pose = bd.make_pose("sitting", agent.pose_rng())
        if inside:
            if free_seats and rng.random() < 0.6:
                seat = free_seats[int(rng.integers(len(free_seats)))]
                seat.taken = True
                agent.seat = seat
                agent.x, agent.y, agent.yaw = (
                    seat.x - 0.06 * math.cos(seat.yaw),
                    seat.y - 0.06 * math.sin(seat.yaw),
                    seat.yaw,
                )
                agent.state, agent.timer = "sit", float(rng.uniform(3, 40))
            else:
                agent.x, agent.y = self._free_spot()
                agent.yaw = float(rng.uniform(0, 2 * math.pi))
                agent.state, agent.timer = "idle", float(rng.uniform(2, 25))
        else:
            dx, dy = self.room.doors[int(rng.integers(len(self.room.doors)))]
            agent.x, agent.y = dx, dy
            if free_seats and rng.random() < 0.55:
                seat = free_seats[int(rng.integers(len(free_seats)))]
                seat.taken = True
                agent.seat = seat
                agent.goal = "sit"
                agent.path = self.grid.path((dx, dy), self._approach(seat))
            else:
                agent.goal = "idle" if rng.random() < 0.7 else "exit"
                target = (
                    self._free_spot()
                    if agent.goal == "idle"
                    else self.room.doors[int(rng.integers(len(self.room.doors)))]
                )
                agent.path = self.grid.path((dx, dy), target)
            first = agent.path[0]
            agent.yaw = math.atan2(first[1] - dy, first[0] - dx)
        self.agents.append(agent)

    def _leave(self, agent: Agent) -> None:
        if agent.seat is not None:
            agent.x, agent.y = self._approach(agent.seat)
            agent.seat.taken = False
            agent.seat = None
        door = self.room.doors[int(self.rng.integers(len(self.room.doors)))]
        agent.path = self.grid.path((agent.x, agent.y), door)
        agent.goal = "exit"
        agent.state = "walk"

    def _walk(self, agent: Agent) -> bool:
        """Advance along the path; True when the path's end is reached."""
        budget = agent.speed * self.dt
        while agent.path and budget > 0:
            tx, ty = agent.path[0]
            d = math.hypot(tx - agent.x, ty - agent.y)
            if d <= budget:
                agent.x, agent.y = tx, ty
                agent.path.pop(0)
                budget -= d
            else:
                agent.x += (tx - agent.x) / d * budget
                agent.y += (ty - agent.y) / d * budget
                want = math.atan2(ty - agent.y, tx - agent.x)
                turn = (want - agent.yaw + math.pi) % (2 * math.pi) - math.pi
                agent.yaw += float(np.clip(turn, -4.0 * self.dt, 4.0 * self.dt))
                budget = 0
        agent.phase += agent.speed * self.dt / 1.3 * 2 * math.pi
        return not agent.path

    def step(self) -> list[Person]:
        """Move everyone on by one frame; returns the people to draw."""
        dt = self.dt
        if len(self.agents) < self.max_people and self.rng.random() < self.arrival_rate * dt:
            self._spawn()
        for agent in list(self.agents):
            if agent.state == "walk":
                if self._walk(agent):
                    if agent.goal == "exit":
                        self.agents.remove(agent)
                        continue
                    if agent.goal == "sit" and agent.seat is not None:
                        agent.state, agent.timer, agent.from_xy = "sit_down", 1.2, (agent.x, agent.y)
                    else:
                        agent.state, agent.timer = "idle", float(self.rng.uniform(3, 20))
            elif agent.state == "sit_down":
                agent.timer -= dt
                if agent.timer <= 0:
                    agent.state, agent.timer = "sit", float(self.rng.uniform(6, 30))
            elif agent.state == "sit":
                agent.timer -= dt
                if agent.timer <= 0:
                    agent.state, agent.timer = "stand_up", 1.0
            elif agent.state == "stand_up":
                agent.timer -= dt
                if agent.timer <= 0:
                    self._leave(agent)
            elif agent.state == "idle":
                agent.timer -= dt
                agent.yaw += float(self.rng.normal(0, 0.02))
                if agent.timer <= 0:
                    if self.rng.random() < 0.3 and len(self.agents) > self.min_people:
                        self._leave(agent)
                    elif self.rng.random() < 0.5:
                        agent.path = self.grid.path((agent.x, agent.y), self._free_spot())
                        agent.state, agent.goal = "walk", "idle"
                    else:
                        self._leave(agent)
        self.time += dt
        people = []
        for agent in self.agents:
            people.append(Person(agent.pid, agent.app, self._pose(agent), *self._place(agent)))
        return people

    def _place(self, agent: Agent) -> tuple[float, float, float]:
        seat = agent.seat
        if agent.state in ("sit_down", "stand_up", "sit") and seat is not None:
            sx, sy = seat.x - 0.06 * math.cos(seat.yaw), seat.y - 0.06 * math.sin(seat.yaw)
            t = self._sit_fraction(agent)
            ax, ay = agent.from_xy if agent.state == "sit_down" else self._approach(seat)
            turn = (seat.yaw - agent.yaw + math.pi) % (2 * math.pi) - math.pi
            return ax + (sx - ax) * t, ay + (sy - ay) * t, agent.yaw + turn * min(1.0, 2 * t)
        return agent.x, agent.y, agent.yaw

    def _sit_fraction(self, agent: Agent) -> float:
        if agent.state == "sit_down":
            return float(np.clip(1 - agent.timer / 1.2, 0, 1))
        if agent.state == "stand_up":
            return float(np.clip(agent.timer / 1.0, 0, 1))
        return 1.0 if agent.state == "sit" else 0.0

    def _pose(self, agent: Agent) -> bd.Pose:
        assert agent.idle_pose is not None and agent.sit_pose is not None
        if agent.state == "walk":
            return bd.make_pose("walking", agent.pose_rng(), phase=agent.phase)
        if agent.state in ("sit_down", "stand_up", "sit"):
            stand = bd.make_pose("standing", agent.pose_rng())
            return stand.lerp(agent.sit_pose, self._sit_fraction(agent))
        return agent.idle_pose
