"""LT-DP online: shortest path over the battery-energy lattice with table edges, paper section 3.2. This
module orchestrates a solve (its phases: LookupDP.solve); the edges are built in `edges.py`, swept and
followed in `lattice.py`, realised in `realise.py`.

Each step's edges (edges.py) are exact at the step's own wheel power and speed, E_shift(k) its offset.
Because every lattice edge of step k changes the battery energy by m * energy_step + E_shift(k), the nodes
of step k+1 are the nodes of step k moved by E_shift(k): the lattice moves with the cumulative shift and
lattice edges land exactly on a node; extra edges land between two, whose cost-to-go is interpolated.
The sweep is a min-plus convolution per step over the nodes reachable from the start (the forward cone)
inside the usable SOC window; the final-SOC target is a steep penalty evaluated exactly at the last
step. The path is followed forward and realised exactly (eq. 26, 39 in exact form): gear, torques and
fuel of each step at its actual power and speed. Energy the path ends above the target is spent in the
best engine-on step; where the interpolated cost-to-go misled the path, the rest of the trip is solved
again from the actual state. With a cost per engine start the engine state is a second dimension.

Replans (`solve(..., edges=, offsets=)`, as PlannerCore makes them) stay on their route's lattice, the one
through the state of the route's first plan: a replan starts between two of its nodes (valued by
interpolation, as after an extra edge). The cost-to-go of a step depends only on the route from there on,
the target and the lattice, so a replan on the same route, lattice and target follows the rows the last
sweep kept (a band around its trajectory, all rows stored) from the measured state instead of sweeping
again. It does not where the trajectory it would search around has moved more than KEPT_BAND_DRIFT from
the kept band's centre, where the state or the path comes within 2 nodes of that band's edge, or where an
edge of the path has to be corrected: then it sweeps a band of its own. The plan is the one a sweep of
those rows gives.

Ties between friction and regenerative braking: FRICTION_TIE_BREAK (see edges.py).
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from ems_dp.errors import EmsDpError, InfeasibleError
from ems_dp.plan import (
    FLAG_BEYOND_DRIVETRAIN,
    FLAG_BRAKE_BELOW_TABLE,
    FLAG_SPEED_BEYOND_TABLE,
    STATUS_BEST_EFFORT,
    STATUS_OK,
    STATUS_TARGET_ADJUSTED,
    Band,
    Plan,
    PlanStats,
    Solver,
    ValueWindow,
)
from ems_dp.solvers.gear_state import NO_GEAR, carries_gear
from ems_dp.solvers.ltdp.edges import ALL_GEARS, NODE_EPS, LatticeEdges, air_density_rows, lattice_offsets, step_edges
from ems_dp.solvers.ltdp.lattice import (
    COST_TO_GO_BYTES,
    Lattice,
    LatticeView,
    NeedsSweep,
    edge_span,
    finite_columns,
    path_losses,
)
from ems_dp.solvers.ltdp.gear_sequence import choose_gears, dwell_kept, gear_masks
from ems_dp.solvers.ltdp.realise import realise_path, spend_leftover
from ems_dp.solvers.ltdp.tables import Tables
from ems_dp.vehicle.demand import Demand
from ems_dp.vehicle.metrics import engine_starts, shift_steps
from ems_dp.vehicle.model import (
    battery_at,
    battery_path,
    battery_sensitivity,
    electric_range,
    electric_torque,
    hybrid_point,
    motor_torque_max,
    shaft_speed,
    step_batteries,
)
from ems_dp.vehicle.params import MODE_ELECTRIC, MODE_HYBRID, Params
from ems_dp.vehicle.validation import check_soc_window

# kg of fuel per J of braking energy left to the friction brakes beyond the most regeneration: far below
# any real fuel difference (1 kJ of battery energy is worth ~0.1 g of fuel), above float32 resolution
FRICTION_TIE_BREAK = 1e-10
MAX_REALISE_RETRIES = 50
SHORTFALL_PENALTY = 100.0   # kg per node short of an unreachable target (above any trip's fuel)
# a step where the path loses more than this (kg) against the cost-to-go triggers a re-solve of the rest
# of the trip from a little before it (at most MAX_TAIL_RESOLVES times per solve)
TAIL_LOSS = 5e-6
TAIL_LOOKBACK = 50
MAX_TAIL_RESOLVES = 3
TAIL_GAIN = 1e-7            # kg a tail re-solve must save to be kept
TARGET_SLACK = 1.0          # J below the target a spliced path may end and still meet it
# Band search (replans): the lattice is restricted to +-BAND_HALF_WIDTH around a previous trajectory; a
# path within BAND_MARGIN nodes of a band edge that is not the SOC window's may be cut off by the band,
# and the solve is repeated on the whole lattice.
BAND_HALF_WIDTH = 300e3     # J (about 0.02 SOC of the shipped 4 kWh battery)
BAND_MARGIN = 2.0           # nodes
# a replan follows a kept band's cost-to-go only while the trajectory it would search around (near) stays
# this close to the kept band's centre at every step: the kept band then holds near +-(BAND_HALF_WIDTH -
# this), almost the band a new search would take (a band centred on an older plan can mislead a path
# without it touching the band's edge)
KEPT_BAND_DRIFT = 100e3     # J
# kg: a realised edge dearer than its interpolated cost by more (or by COST_TOLERANCE_REL of it) is
# corrected and re-solved
COST_TOLERANCE = 1e-6
COST_TOLERANCE_REL = 1e-3
MAX_COST_CORRECTIONS = 8
# nodes: a path ending more than REACH_EPS below the target has missed it (a node position: edges.NODE_EPS)
REACH_EPS = 1e-3
# nodes the lattice holds below the SOC window's lower and above its upper bound (room for the offsets and
# an interpolation either side)
LATTICE_PAD_BELOW = 2
LATTICE_PAD_ABOVE = 3
# floats per layer a tail re-solve's own buffers may grow to (a larger one takes the main buffers, and the
# cost-to-go kept for replans is lost)
TAIL_BUFFER = 1_000_000
# The battery over the SOC (battery.model: table): each step's edges are evaluated with the battery of the
# state a reference trajectory has there; a cold solve starts from the straight line to its target and
# solves again along the trajectory found until it moves less than this (J) at every step boundary (at most
# BATTERY_PASSES solves). The plan's energies are then those of its torques from the battery of each state
# it reaches (model.battery_path). Each pass after the first searches only within its trust region around
# the trajectory before (a hard band), TRUST_FIRST wide either side, then TRUST_SHRINK times the last and no
# wider than TRUST_GROW times the last pass's move, down to TRUST_MIN: the edges hold for states near the
# reference, and a path free to leave it swung between a high and a low trajectory pass after pass (the
# 2 h drive, 0.9 -> 0.3, with every loss model on).
BATTERY_REF_TOLERANCE = 15e3   # J (0.001 of the shipped 4 kWh battery)
BATTERY_PASSES = 12
TRUST_FIRST = 1.5e6            # J (~0.1 SOC of 4 kWh)
TRUST_SHRINK = 0.6
TRUST_MIN = 20e3               # J
TRUST_GROW = 2.0
BATTERY_TARGET_SLACK = 1e-6    # -, SOC below its target a pass's plan may end (its energies re-evaluated) and count
# With the gear as a state (a cost per shift, a minimum dwell): rounds of gears chosen along the path and the
# path solved again with them (_solve_gears)
GEAR_ROUNDS = 2
BEST_EFFORT_BISECTIONS = 24  # halvings of a step's power towards the most the drivetrain delivers (~6e-8)
# Value window of a plan (setpoints.ValueWindow, for the execution at the measured demand): the cost-to-go
# at these nodes around the path at every step boundary. Fine near the path (the slope: the energy price),
# coarse further out: the measured state wanders off the path between replans (SOC drift up to the replan
# threshold, 144 kJ at 0.01 of 4 kWh) and a step moves it by up to the battery's power limit (~60 kJ).
VALUE_OFFSETS = np.array([-250, -200, -155, -115, -85, -62, -45, -32, -23, -16, -11, -7, -4, -2, -1, 0,
                          1, 2, 4, 7, 11, 16, 23, 32, 45, 62, 85, 115, 155, 200, 250], np.int64)
VALUE_SPREAD = 250          # nodes either side of the start whose cost-to-go is computed (Lattice spread)




def require_soc_window(params: Params, soc_initial: float, soc_final: float) -> None:
    """Raise InfeasibleError unless both SOCs lie in the usable window (validation.check_soc_window)."""
    why = check_soc_window(params, soc_initial, soc_final)
    if why:
        raise InfeasibleError(why)


ON_UNREACHABLE = ("raise", "nearest")   # what solve does when the final-SOC target cannot be reached








@dataclass
class _Kept:
    """A route's last lattice solve (all rows stored) whose cost-to-go later replans may follow again."""

    origin: LatticeEdges       # the route's edges
    edges: LatticeEdges        # the solve's (uncorrected)
    lattice: Lattice
    q: np.ndarray              # its lattice offsets (lattice_offsets) per step boundary
    n_base: int
    y_target: float
    e_target: float            # J
    win: tuple                 # (lo, hi) its windows per step boundary
    full: tuple | None         # (lo, hi) the SOC windows, where it searched a band
    centre: np.ndarray | None  # J per step boundary: the trajectory its band was centred on
    gen: int                   # generation of the buffers it lives in


class LookupDP:
    """LT-DP solver bound to one set of tables (build once, solve many times).

    solve() plans from any step of a route, starting at a measured SOC, down to a final-SOC target.
    """

    def __init__(self, tables: Tables, params: Params, cost_to_go_bytes: float = COST_TO_GO_BYTES):
        self.tables = tables
        self.params = params
        # memory for the cost-to-go of one solve: beyond it the lattice keeps checkpoint rows only and
        # sweeps the rows between two of them again as the path reaches them (same path, same numbers)
        self.cost_to_go_bytes = float(cost_to_go_bytes)
        self._flat = [None, None]
        self._flat_tail = [None, None]
        self._gen = 0              # bumped whenever the main buffers are handed out for a sweep
        self._kept: _Kept | None = None
        self._rcache = None
        self._sustaining = False   # inside _solve_sustained's own solve
        self._along = False        # inside _solve_along's passes (which judge a plan beyond its battery)
        self._trust = 0.0          # J, inside a pass after _solve_along's first: the trust region's half-width
        self._beyond = 0           # steps of the last plan beyond the battery of their own state
        self._allow = None         # inside _solve_gears: the gears its edges may use (edges.step_edges)
        self._gear_cache = None    # (route edges, their first step, edges held to each gear): _gear_edges
        t = tables
        self._p0 = float(t.power[0])
        self._dp = float(t.power[1] - t.power[0])
        self._dv = float(t.speed[1] - t.speed[0])
        # per speed: the highest power row that some edge meets (for best-effort planning)
        # (at the densest air: at altitude a step above what its exact edges meet is bisected, _best_effort)
        self._top_row = np.array([np.flatnonzero(t.feasible[0, :, iv]).max() if t.feasible[0, :, iv].any() else -1
                                  for iv in range(len(t.speed))])

    def _realised(self, steps: int):
        """The realisation cache of realise_path, for steps 0..steps-1 of a route (grown on demand). A
        replan re-realises only the steps whose edge changed."""
        c = self._rcache
        if c is None or c[0].shape[0] < steps:
            n = max(steps, 2 * (c[0].shape[0] if c is not None else 0))
            new = (np.zeros((n, 8)), np.full((n, 3), -2, np.int64))
            if c is not None:
                new[0][: c[0].shape[0]] = c[0]
                new[1][: c[1].shape[0]] = c[1]
            c = self._rcache = new
        return c

    def _buffer(self, n: int, layer: int = 0) -> np.ndarray:
        """Cost-to-go storage (n float32 values) reused across solves, so that a replan pays no page
        faults; layer 1: the engine-off state's."""
        self._gen += 1
        buf = self._flat[layer]
        if buf is None or buf.size < n:
            buf = self._flat[layer] = np.empty(max(n, 1), np.float32)
        return buf

    def forget(self) -> None:
        """Drop the cost-to-go kept for replans (and the edges it holds), e.g. when a route is replaced."""
        self._kept = None
        self._gear_cache = None

    def _tail_buffer(self, n: int, layer: int = 0) -> np.ndarray:
        """A tail re-solve's buffers: its own while small, so that the cost-to-go kept for replans stays."""
        if n > TAIL_BUFFER:
            return self._buffer(n, layer)
        buf = self._flat_tail[layer]
        if buf is None or buf.size < n:
            buf = self._flat_tail[layer] = np.empty(n, np.float32)
        return buf

    @classmethod
    def from_config(cls, tables, params, solver_cfg=None):
        if solver_cfg is None:
            return cls(tables, params)
        return cls(tables, params, solver_cfg["ltdp"]["cost_to_go_mb"] * 1e6)

    def warm_up(self, preallocate_steps: int = 0) -> None:
        """Compile / load the numba kernels and pre-fault the cost-to-go buffer for a whole-lattice solve
        of that many steps (at most the memory budget).

        Run once before the first real-time solve: the first touch of a 30 MB buffer costs a good part of
        a solve.
        """
        t = self.tables
        n = 4
        v = np.full(n + 1, 10.0)
        from ems_dp.vehicle.demand import step_demand
        d = step_demand(v, np.zeros(n + 1), t.dt, self.params)
        mid = 0.5 * (self.params.e_min + self.params.e_max) / self.params.e_cap
        self.solve(d, mid, self.params.e_min / self.params.e_cap, on_unreachable="nearest")
        if preallocate_steps > 0:
            n = math.ceil(self.params.e_max / t.energy_step) - math.floor(self.params.e_min / t.energy_step) + 5
            cols = n + 2 * t.n_m + 16
            layers = 2 if self.params.eng_start > 0.0 else 1
            size = min(preallocate_steps * cols, int(self.cost_to_go_bytes / (4 * layers)) + 16 * cols)
            for layer in range(layers):
                self._buffer(size, layer).fill(np.inf)

    # -- eq. 34-36: where each step looks the tables up -----------------------------------------
    def lookup(self, demand: Demand):
        """Per-step table coordinates and the demand the plan can meet.

        Returns (ip, fp, iv, fv, power, speed, flags): the power rows ip, ip + 1 and the speed rows iv,
        iv + 1 around the step's demand with the interpolation weights fp, fv towards the upper ones, and
        the wheel power (W) and speed (m/s) planned for; the speed is the demand's, the power too except
        where it is beyond the drivetrain or the tables (flagged, best effort; a speed beyond the tables is
        flagged and takes the gears of their top row).
        """
        t = self.tables
        K = demand.n_steps
        n_p, n_v = t.gear.shape[1:3]
        power = demand.power.astype(np.float64).copy()
        speed = demand.speed.astype(np.float64).copy()
        flags = np.zeros(K, np.int64)
        moving = ~demand.stopped
        # beyond the tables' top speed: their top row names the gears, the edges are still evaluated at the
        # step's own speed (planned at the top row's speed, a set-point broke the limits at its own)
        fast = moving & (speed > t.speed[-1])
        flags[fast] |= FLAG_SPEED_BEYOND_TABLE
        y = np.clip(speed / self._dv, 0.0, n_v - 1)
        iv = np.minimum(np.floor(y).astype(np.int64), n_v - 2)
        fv = y - iv
        fv[fv < 1e-12] = 0.0
        # best effort above what some edge meets at both speed rows (a creeping step between standstill
        # and the first moving row counts against the first moving row)
        top = np.minimum(self._top_row[np.maximum(iv, 1)], np.where(fv > 0, self._top_row[iv + 1], n_p))
        over = moving & (power > t.power[np.maximum(top, 0)])
        flags[over] |= FLAG_BEYOND_DRIVETRAIN
        power[over] = t.power[np.maximum(top[over], 0)]
        below = moving & (power < t.power[0])
        flags[below] |= FLAG_BRAKE_BELOW_TABLE
        x = np.clip((power - self._p0) / self._dp, 0.0, n_p - 1)
        ip = np.minimum(np.floor(x).astype(np.int64), n_p - 2)
        fp = x - ip
        fp[fp < 1e-12] = 0.0
        power[~moving] = 0.0
        speed[~moving] = 0.0
        return ip, fp, iv, fv, power, speed, flags

    def edges(self, demand: Demand, energy: np.ndarray | None = None, price: np.ndarray | None = None,
              allow: np.ndarray | None = None):
        """Edge costs of every step: a LatticeEdges with lattice costs [K, n_m] (kg, float32), offsets
        (J), extra edges, table coordinates and flags. energy: the battery's energy (J) at each step's
        start along which the battery of each step is taken (`battery.model: table`; K or K + 1 values,
        default: the battery at half its energy everywhere); the constant battery does not depend on it.
        price: kg per J of dE added to each step's edges as the sweep sees them (`battery_price`). allow: the
        gears each step may use (edges.step_edges; default any)."""
        t, p = self.tables, self.params
        K = demand.n_steps
        if allow is None:
            allow = self._allow       # inside _solve_gears: its gears
        if energy is None:
            energy = np.full(K, 0.5 * p.e_cap)
        energy = np.ascontiguousarray(np.asarray(energy, float)[:K])
        if energy.shape != (K,):
            raise EmsDpError(f"edges: energy has {energy.size} values, the demand {K} steps")
        bat = np.empty((K, 3))
        step_batteries(energy, p, bat)
        ip, fp, iv, fv, power, speed, flags = self.lookup(demand)
        rho = np.ascontiguousarray(demand.air_density, np.float64)
        irho, frho = air_density_rows(t.air_density, rho)
        mx = len(p.ratios) * (len(p.eng_kinks) + 1)
        two = p.eng_start > 0.0       # a cost per engine start: the engine state becomes a dimension
        e = LatticeEdges(cost=np.empty((K, t.n_m), np.float32),
                         cost_e=np.empty((K if two else 0, t.n_m), np.float32), shift=np.empty(K),
                         xn=np.empty(K, np.int64),
                         xim=np.empty((K, mx)), xcost=np.empty((K, mx)), xgear=np.empty((K, mx), np.int64),
                         xte=np.empty((K, mx)), xtm=np.empty((K, mx)), rho=rho, irho=irho, frho=frho, ip=ip, fp=fp,
                         iv=iv, fv=fv, power=power, speed=speed, flags=flags, im_lo=np.empty(K, np.int64),
                         im_hi=np.empty(K, np.int64), col_ptr=None, col_idx=None, col_ptr_e=None, col_idx_e=None,
                         bat=bat, price=np.zeros(K), xcost_sweep=None,
                         allow=np.full(K, ALL_GEARS, np.int64) if allow is None else np.asarray(allow, np.int64))
        step_edges(power, speed, demand.stopped, rho, irho, frho, ip, fp, iv, fv, t.gear, e.allow, t.m_min,
                   t.energy_step, t.dt,
                   p, bat, FRICTION_TIE_BREAK, e.cost, e.cost_e, e.shift, e.xn, e.xim, e.xcost, e.xgear, e.xte, e.xtm)
        e.im_lo[:], e.im_hi[:] = edge_span(e.cost, e.cost_e, e.xn, e.xim)
        if np.all(e.allow == ALL_GEARS):    # (a step held to one gear may have none: the gear is not for it)
            self._best_effort(e, demand.stopped)
        (e.col_ptr, e.col_idx), (e.col_ptr_e, e.col_idx_e) = finite_columns(e.cost), finite_columns(e.cost_e)
        used = max(int(e.xn.max()), 1) if K else 1       # a step keeps far fewer than mx (hull): ~15 MB less
        if used < mx:                                    # per 2 h route
            for name in ("xim", "xcost", "xgear", "xte", "xtm"):
                setattr(e, name, np.ascontiguousarray(getattr(e, name)[:, :used]))
        e.xcost_sweep = e.xcost
        if price is not None and np.any(price != 0.0):
            price = np.ascontiguousarray(np.asarray(price, float)[:K])
            de = (t.m_min + np.arange(t.n_m)) * t.energy_step + e.shift[:, None]       # J per column
            e.cost += (price[:, None] * de).astype(np.float32)
            if two:
                e.cost_e += (price[:, None] * de).astype(np.float32)
            live = np.arange(e.xim.shape[1])[None, :] < e.xn[:, None]      # (beyond xn: not written)
            e.xcost_sweep = np.where(live, e.xcost + price[:, None] * ((t.m_min + np.where(live, e.xim, 0.0))
                                                                      * t.energy_step + e.shift[:, None]), 0.0)
            e.price = price
        return e

    def battery_price(self, plan: Plan) -> np.ndarray | None:
        """kg per J of each step's dE that makes the sweep, whose battery is the reference trajectory's
        (`plan`'s) at every state of a step, see how the state changes the rest of the trip to first order:
        a step that leaves the battery lower makes each later step's internal energy change for its
        terminal power larger where the resistance over OCV^2 falls with the SOC (and smaller where it
        rises), by dt P^2 dc/dE per J lower, valued at the plan's marginal fuel per J there (the slope of
        its cost-to-go). None with the constant battery or without a cost-to-go to price with."""
        p = self.params
        w = plan.value
        if not p.bat_model or w is None or plan.n_steps < 2:
            return None
        energy = np.asarray(plan.soc, float) * p.e_cap
        i0 = int(np.searchsorted(w.offsets, 0.0))
        if not (0 < i0 < w.offsets.size - 1 and w.offsets[i0] == 0.0):
            return None
        # kg/J at each boundary: the slope just above the path (below it, near the end, lies the target's
        # shortfall penalty)
        slope = (w.on[:, i0 + 1] - w.on[:, i0]) / (w.offsets[i0 + 1] - w.offsets[i0])
        lam = np.where(np.isfinite(slope), np.maximum(-slope, 0.0), 0.0)
        lam[-1] = 0.0       # the terminal cost: a penalty, not fuel
        typical = np.median(lam[lam > 0.0]) if np.any(lam > 0.0) else 0.0
        lam = np.minimum(lam, 4.0 * typical)     # (where an engine start hangs on a node, the slope jumps)
        g = np.empty(plan.n_steps)
        battery_sensitivity(energy, self.tables.dt, p, g)                        # J per J at each step
        g *= lam[1:]                                               # kg per J its start is lower
        return np.cumsum(g[::-1])[::-1] - g                        # what 1 J more dE costs all later steps

    def _best_effort(self, e: "LatticeEdges", stopped) -> None:
        """A moving step with no edge at its exact power and speed (the table's rows around it meet it, the
        gears at the step's own speed do not): planned at the most the drivetrain does there (bisected
        power, BEST_EFFORT_TOL of the demand), flagged FLAG_BEYOND_DRIVETRAIN."""
        bad = np.flatnonzero((e.im_lo < 0) & ~np.asarray(stopped) & (e.power > 0.0))
        for k in bad:
            lo, hi = 0.0, float(e.power[k])
            for _ in range(BEST_EFFORT_BISECTIONS):
                mid = 0.5 * (lo + hi)
                if self._step_edges_at(e, k, mid, stopped):
                    lo = mid
                else:
                    hi = mid
            self._step_edges_at(e, k, lo, stopped)
            e.power[k] = lo
            e.flags[k] |= FLAG_BEYOND_DRIVETRAIN
        if bad.size:
            e.im_lo[bad], e.im_hi[bad] = edge_span(e.cost[bad], e.cost_e[bad] if e.cost_e.shape[0] else e.cost_e,
                                                   e.xn[bad], e.xim[bad])

    def _step_edges_at(self, e: "LatticeEdges", k: int, power: float, stopped) -> bool:
        """Step k's edges at wheel power `power` (W) into e; whether it has one."""
        t = self.tables
        x = min(max((power - self._p0) / self._dp, 0.0), t.gear.shape[1] - 1)
        ip = min(int(math.floor(x)), t.gear.shape[1] - 2)
        fp = x - ip if x - ip >= 1e-12 else 0.0
        e.ip[k], e.fp[k] = ip, fp
        s = slice(k, k + 1)
        two = e.cost_e.shape[0] > 0
        step_edges(np.array([power]), e.speed[s], np.asarray(stopped)[s], e.rho[s], e.irho[s], e.frho[s], e.ip[s],
                   e.fp[s], e.iv[s], e.fv[s], t.gear, e.allow[s], t.m_min, t.energy_step, t.dt, self.params, e.bat[s],
                   FRICTION_TIE_BREAK,
                   e.cost[s], e.cost_e[s] if two else e.cost_e, e.shift[s], e.xn[s], e.xim[s], e.xcost[s], e.xgear[s],
                   e.xte[s], e.xtm[s])
        return bool(np.isfinite(e.cost[k]).any() or (two and np.isfinite(e.cost_e[k]).any()) or e.xn[k] > 0)

    # -- the solve --------------------------------------------------------------------------
    def solve(self, demand: Demand, soc_initial: float, soc_final: float, start_step: int = 0,
              on_unreachable: str = "raise", engine_on: bool = False, near: np.ndarray | None = None,
              edges: "LatticeEdges | None" = None, offsets: np.ndarray | None = None,
              last_gear: int = NO_GEAR) -> Plan:
        """Plan demand's steps from soc_initial to at least soc_final.

        With a cost per gear shift or a minimum dwell (gear_state) the gears of the path are chosen again
        with the gear as a state (gear_sequence.py; last_gear: the gear engaged before the first step).
        Other arguments: see `_solve_path`.
        """
        t0 = time.perf_counter()
        plan = self._solve_path(demand, soc_initial, soc_final, start_step, on_unreachable, engine_on, near, edges,
                                offsets)
        if carries_gear(self.params, self.tables.dt):
            plan = self._solve_gears(plan, demand, soc_initial, soc_final, start_step, on_unreachable, engine_on,
                                     last_gear, edges)
            plan.solve_seconds = time.perf_counter() - t0
        return plan

    def _gear_edges(self, demand: Demand, energy: np.ndarray, edges: "LatticeEdges | None") -> list:
        """The edges of every step held to each gear (gear_sequence.choose_gears), along `energy` (J, the
        battery over the SOC). A replan on its route's edges (`edges`, a slice of them) takes the ones of the
        route's last replan from its own step on (with the constant battery: they do not depend on it)."""
        K, G = demand.n_steps, len(self.params.ratios)
        root = None if edges is None else (edges.origin if edges.origin is not None else edges)
        k0 = 0 if edges is None else edges.k0
        c = self._gear_cache
        if root is not None and not self.params.bat_model and c is not None and c[0] is root and c[1] <= k0 \
                and c[2][0].cost.shape[0] - (k0 - c[1]) == K:
            return [e.slice(k0 - c[1]) for e in c[2]]
        out = [self.edges(demand, energy, allow=np.full(K, 1 << g, np.int64)) for g in range(G)]
        self._gear_cache = (root, k0, out) if root is not None else None
        return out

    def _solve_gears(self, plan: Plan, demand: Demand, soc_initial: float, soc_final: float, start_step: int,
                     on_unreachable: str, engine_on: bool, last_gear: int, edges=None) -> Plan:
        """With the gear as a state (gear_sequence.py): gears chosen along the path, the path solved again
        with each step held to its gear, GEAR_ROUNDS times or until the gears repeat; the plan of the least
        fuel with its shifts' charges that keeps the dwell and its target."""
        p, t, K = self.params, self.tables, demand.n_steps
        plan.fuel = plan.fuel + p.gear_shift * shift_steps(plan.gear, last_gear)
        best = plan if dwell_kept(plan, demand, p, last_gear) else None
        energy = plan.soc[:K] * p.e_cap
        gear_edges = self._gear_edges(demand, energy, edges)
        tried = []
        cur = plan
        for _ in range(GEAR_ROUNDS):
            gears = choose_gears(gear_edges, cur, demand, p, t.m_min, t.energy_step, last_gear)
            if gears is None or any(np.array_equal(gears, g) for g in tried):
                break
            tried.append(gears)
            self._allow = gear_masks(gears)
            try:
                cand = self._solve_path(demand, soc_initial, soc_final, start_step, on_unreachable, engine_on)
            except InfeasibleError:
                break
            finally:
                self._allow = None
            cand.fuel = cand.fuel + p.gear_shift * shift_steps(cand.gear, last_gear)
            ends = cand.soc_final >= cand.soc_target_used - BATTERY_TARGET_SLACK
            if ends and dwell_kept(cand, demand, p, last_gear) and (best is None or cand.fuel_total < best.fuel_total):
                best = cand
            cur = cand
        if best is None:
            raise InfeasibleError("no plan keeps the gears' minimum dwell")
        best.stats = dataclasses.replace(best.stats, gear_rounds=len(tried))
        return best

    def _solve_path(self, demand: Demand, soc_initial: float, soc_final: float, start_step: int = 0,
                    on_unreachable: str = "raise", engine_on: bool = False, near: np.ndarray | None = None,
                    edges: "LatticeEdges | None" = None, offsets: np.ndarray | None = None) -> Plan:
        """Plan demand's steps from soc_initial to at least soc_final, each edge in its least-fuel gear.

        on_unreachable: "raise" (InfeasibleError with the reachable range) or "nearest" (plan to the
        nearest reachable final SOC and report status target_adjusted). engine_on: whether the engine
        runs before the first step (with `engine.start_fuel` > 0, starting it costs that fuel).
        near: battery energy (J, per step boundary, K + 1) of a trajectory the optimum is expected close
        to (a replan): the lattice is first searched within +-BAND_HALF_WIDTH of it, and on the whole
        lattice only if the path found touches the band (or the band has no plan); stats.band says
        which. edges: this demand's `edges` if already known (e.g. a slice of the route's; not modified).
        offsets: the lattice to plan on (lattice_offsets per step boundary, K + 1; default: the one with a
        node at the initial state): a replan on its route's lattice starts between two nodes, and a solve
        with edges given keeps its cost-to-go, so that the next replan on the same lattice, route and
        target follows it again instead of sweeping (stats.reused_cost_to_go; the same plan a sweep
        of the same band would give). A start within a node of the SOC window's bounds plans on the
        lattice through the initial state instead.
        """
        t0 = time.perf_counter()
        p = self.params
        if on_unreachable not in ON_UNREACHABLE:
            raise EmsDpError(f"on_unreachable must be one of {', '.join(ON_UNREACHABLE)}, got {on_unreachable!r}")
        require_soc_window(p, soc_initial, soc_final)
        K = demand.n_steps
        if K < 1:
            raise InfeasibleError("nothing to plan: the route has no step left")
        if edges is None and p.bat_model:
            return self._solve_along(demand, soc_initial, soc_final, start_step, on_unreachable, engine_on, near, t0)
        if edges is None:
            e = self.edges(demand)
            e.owned = True
        else:       # the solve may correct or drop edges: on copies, made when it does
            e = edges.view()
        if offsets is not None:
            offsets = np.asarray(offsets, float)
            if offsets.shape != (K + 1,):
                raise EmsDpError(f"offsets has {offsets.size} values, the plan {K + 1} step boundaries")
        keep = edges is not None and offsets is not None    # a route's lattice: later replans may follow it
        t_edges = time.perf_counter() - t0
        stopped = np.ascontiguousarray(demand.stopped)
        e0, e_target = soc_initial * p.e_cap, soc_final * p.e_cap
        try:
            r, e, band, reused, band_reason = self._search(e, stopped, e0, e_target, on_unreachable, start_step,
                                                           demand, engine_on, near, offsets, keep)
        except _WindowInfeasible as exc:
            if on_unreachable != "nearest" or self._sustaining:
                raise
            return self._solve_sustained(demand, soc_initial, soc_final, start_step, engine_on, str(exc), t0)
        r, done, tails = self._resolve_tails(e, r, stopped, start_step, engine_on, band)
        plan = self._assemble(e, r, done, demand, soc_final, start_step, engine_on, t_edges, tails, band, band_reason,
                              reused)
        if p.bat_model:
            self._settle(e, plan, stopped, e0, engine_on)
            if self._beyond and not self._along:
                # never a plan with a torque its battery cannot take: the edges' trajectory (a replan's route
                # edges) was too far from it; the passes from this state instead
                return self._solve_along(demand, soc_initial, soc_final, start_step, on_unreachable, engine_on,
                                         near, t0)
        plan.solve_seconds = time.perf_counter() - t0
        return plan

    def _settle(self, e: "LatticeEdges", plan: Plan, stopped, e0: float, engine_on: bool) -> None:
        """The plan's energies those of its torques, each step from the battery of its own state (its edges
        had the reference's); what that moves its end from the lattice's is spent, or made up, in its best
        engine-on step (spend_leftover), so that it ends where the lattice's path did."""
        p, dt = self.params, self.tables.dt
        K = plan.n_steps
        end = float(plan.soc[-1]) * p.e_cap
        energy = np.empty(K + 1)
        beyond = np.zeros(K, np.bool_)
        planned = -np.diff(plan.soc) * p.e_cap
        bad = battery_path(e.speed, stopped, plan.gear, plan.t_em, planned, e0, dt, p, energy, beyond)
        for _ in range(3):      # an engine-on step beyond its own state's battery: its planned dE, split there
            if not bad or not self._resplit(e, plan, np.flatnonzero(beyond), planned, energy, engine_on):
                break
            bad = battery_path(e.speed, stopped, plan.gear, plan.t_em, planned, e0, dt, p, energy, beyond)
        off = energy[-1] - end
        if bad == 0 and abs(off) > 1.0:
            bat = np.empty((K, 3))
            step_batteries(energy[:K], p, bat)
            engine = plan.fuel - p.eng_start * engine_starts(plan.mode, engine_on)
            if spend_leftover(e.power, e.speed, e.rho, plan.gear, plan.mode, plan.t_ice, plan.t_em, plan.fuel,
                              energy, off, dt, p, bat, engine) != 0.0:
                bad = battery_path(e.speed, stopped, plan.gear, plan.t_em, -np.diff(energy), e0, dt, p, energy,
                                   beyond)
        plan.soc = energy / p.e_cap
        self._beyond = bad

    def _resplit(self, e: "LatticeEdges", plan: Plan, steps, planned, energy, engine_on: bool) -> bool:
        """The steps among `steps` made feasible with the battery of the state they start from (energy, J):
        a fuel-free braking step regenerates the dE nearest its planned one (J) that this battery takes (the
        friction brakes the rest), another step is split again with the engine for its planned dE; whether
        any changed."""
        p, dt = self.params, self.tables.dt
        n_t = p.mot_t.shape[0]
        tk, pk = np.empty(2 * n_t - 1), np.empty(2 * n_t - 1)
        starts = p.eng_start * engine_starts(plan.mode, engine_on)
        changed = False
        for k in steps:
            if plan.gear[k] < 1:
                continue
            if plan.mode[k] == MODE_ELECTRIC and e.power[k] < 0.0:
                # (planned at the charge limit of the reference's battery, a hair beyond this state's)
                b = battery_at(float(energy[k]), p)
                g = int(plan.gear[k]) - 1
                lo, hi, t_req = electric_range(float(e.power[k]), float(e.speed[k]), g, dt, p, b, tk, pk)
                if lo == lo:
                    de = min(max(float(planned[k]), lo), hi)
                    w = shaft_speed(float(e.speed[k]), p.ratios[g], p.r_wheel)
                    tm = electric_torque(de, t_req, motor_torque_max(w, p), dt, p, b, tk, pk)
                    if tm == tm:
                        plan.t_em[k] = tm
                        changed = True
                continue
            # (a fuel-free step the battery cannot take there: the engine helps, at the same dE)
            f, te, tm, _ = hybrid_point(float(e.power[k]), float(e.speed[k]), int(plan.gear[k]) - 1,
                                        float(planned[k]), dt, float(e.rho[k]), p, battery_at(float(energy[k]), p),
                                        tk, pk)
            if f < math.inf:
                plan.t_ice[k], plan.t_em[k], plan.fuel[k] = te, tm, f + starts[k]
                plan.mode[k] = MODE_HYBRID
                changed = True
        return changed

    def _solve_sustained(self, demand: Demand, soc_initial: float, soc_final: float, start_step: int,
                         engine_on: bool, reason: str, t0: float) -> Plan:
        """Best effort where the demand cannot be met within the SOC window (a prediction far above what the
        car drives, or a steep climb from a low SOC): every step that can run the engine but has no edge
        without discharging the battery is planned at the most the drivetrain gives there with a battery
        energy change <= 0 (bisected, BEST_EFFORT_TOL of its demand), flagged FLAG_BEYOND_DRIVETRAIN. The
        steps the engine cannot take (too slow to couple it) keep their demand."""
        p = self.params
        e = self.edges(demand)
        stopped = np.asarray(demand.stopped)
        power = np.array(demand.power, float)
        w_gear = np.outer(np.asarray(demand.speed, float), p.ratios) / p.r_wheel
        engine_can = np.any((w_gear >= p.eng_wmin) & (w_gear <= p.eng_wmax), axis=1)
        capped = []
        for k in np.flatnonzero(~stopped & (power > 0.0) & engine_can):
            if self._discharge_free(e, k):
                continue
            lo, hi = 0.0, float(e.power[k])
            for _ in range(BEST_EFFORT_BISECTIONS):
                mid = 0.5 * (lo + hi)
                self._step_edges_at(e, k, mid, stopped)
                lo, hi = (mid, hi) if self._discharge_free(e, k) else (lo, mid)
            power[k] = lo
            capped.append(k)
        if not capped:
            raise InfeasibleError(reason)
        moving = np.asarray(demand.speed) > 0.0
        force = np.where(moving, power / np.where(moving, demand.speed, 1.0), demand.force)
        self._sustaining = True
        try:
            plan = self._solve_path(dataclasses.replace(demand, power=power, force=force), soc_initial, soc_final,
                                    start_step, "nearest", engine_on)
        finally:
            self._sustaining = False
        plan.flags[capped] |= FLAG_BEYOND_DRIVETRAIN
        plan.status = STATUS_BEST_EFFORT if plan.status == STATUS_OK else plan.status
        plan.message = ((plan.message + "; ") if plan.message else "") + (
            f"{reason}: {len(capped)} step(s) planned at the most the drivetrain sustains without the battery")
        plan.solve_seconds = time.perf_counter() - t0
        return plan

    def _discharge_free(self, e: "LatticeEdges", k: int) -> bool:
        """Whether step k of e has an edge that does not discharge the battery (dE <= 0)."""
        de = self.tables.energy_step
        top = int(math.floor(-e.shift[k] / de - self.tables.m_min + NODE_EPS))   # last column with dE <= 0
        if top >= 0 and np.isfinite(e.cost[k, : top + 1]).any():
            return True
        if e.cost_e.shape[0] and top >= 0 and np.isfinite(e.cost_e[k, : top + 1]).any():
            return True
        n = int(e.xn[k])
        return bool(n and np.any((self.tables.m_min + e.xim[k, :n]) * de + e.shift[k] <= 0.0))

    def _solve_along(self, demand: Demand, soc_initial: float, soc_final: float, start_step: int,
                     on_unreachable: str, engine_on: bool, near, t0: float) -> Plan:
        """A solve with the battery over the SOC (`battery.model: table`): the edges evaluated with the
        battery along a reference trajectory (`near`, else the straight line to the target), solved, and
        again along the trajectory found until it moves by less than BATTERY_REF_TOLERANCE."""
        p, K = self.params, demand.n_steps
        if near is not None and np.asarray(near).shape == (K + 1,):
            ref = np.asarray(near, float)
        else:
            ref = np.linspace(soc_initial * p.e_cap, soc_final * p.e_cap, K + 1)
        t_edges = 0.0
        price = None
        best = None
        trust = TRUST_FIRST
        for passes in range(1, BATTERY_PASSES + 1):
            ts = time.perf_counter()
            e = self.edges(demand, ref[:K], price)
            e.owned = True
            t_edges += time.perf_counter() - ts
            self._along = True
            self._trust = trust if passes > 1 else 0.0
            try:
                plan = self._solve_path(demand, soc_initial, soc_final, start_step, on_unreachable, engine_on,
                                        ref if passes > 1 else near, edges=e)
            finally:
                self._along = False
                self._trust = 0.0
            feasible = self._beyond == 0        # (an infeasible pass still gives the next its reference)
            found = plan.soc * p.e_cap
            # (its exact states may leave the SOC window by the drift from the lattice's: one inside ranks first)
            inside = bool(np.all(found >= p.e_min - 1.0) and np.all(found <= p.e_max + 1.0))
            moved = float(np.max(np.abs(found - ref)))
            # the next trust region: shrinking, and no wider than twice this pass's move (a replan's first
            # pass moves little: its next ones stay near it)
            trust = max(min(trust * TRUST_SHRINK if passes > 1 else trust, TRUST_GROW * moved), TRUST_MIN)
            ref = found
            # every pass's plan is exact at its own states: the least fuel of those that end at their target
            ends = plan.soc_final >= plan.soc_target_used - BATTERY_TARGET_SLACK
            rank = (feasible, inside, ends, -float(np.sum(plan.fuel)))
            if best is None or rank > best[0]:
                best = (rank, plan)
            priced = price is not None
            price = self.battery_price(plan)
            if moved < BATTERY_REF_TOLERANCE and (priced or price is None) and ends:
                break
        if not best[0][0]:
            raise InfeasibleError(f"no plan within the battery of its own states in {passes} passes (each had a "
                                  f"step beyond the battery of the state it reaches)")
        plan = best[1]
        if not best[0][2] and plan.status == STATUS_OK:     # honest about an end the passes did not settle
            plan.status = STATUS_TARGET_ADJUSTED
            plan.soc_target_used = float(plan.soc_final)
            plan.message = (f"the passes along the battery's trajectory did not settle ({passes}, the last moved "
                            f"{moved / 1e3:.0f} kJ): the plan ends at SOC {plan.soc_final:.4f}")
        plan.stats = dataclasses.replace(plan.stats, edges_s=t_edges, battery_passes=passes,
                                         battery_ref_moved_j=moved)
        plan.solve_seconds = time.perf_counter() - t0
        return plan

    def _search(self, e: "LatticeEdges", stopped, e0: float, e_target: float, on_unreachable: str,
                start_step: int, demand: Demand, engine_on: bool, near, offsets, keep: bool):
        """Solve phase 1, the path: a replan (`near` given) first follows the kept cost-to-go from the
        measured state (warm start), then searches a band around `near`; the whole lattice decides
        otherwise, or when the band cannot hold the optimum. Returns (result, the edges it was found on,
        Band, whether the kept cost-to-go was followed, why the band fell back)."""
        K = demand.n_steps
        r, band, reused, band_reason = None, Band.OFF, False, ""
        if near is not None:
            near = np.asarray(near, float)
            if near.shape != (K + 1,):
                raise EmsDpError(f"near has {near.size} values, the plan {K + 1} step boundaries")
            warm = self._warm_start(e, e0, e_target, K, offsets, near) if keep and not self._trust else None
            if warm is not None:        # the kept cost-to-go, followed from the measured state
                try:
                    we = warm[0].edges.slice(warm[1])
                    r = self._lattice_solve(we, stopped, e0, e_target, on_unreachable, start_step, demand,
                                            engine_on, warm=warm)
                    e, band, reused = we, Band.USED, True
                except (_BandMiss, NeedsSweep, InfeasibleError):
                    r = None
            if r is None:
                try:
                    half = self._trust or BAND_HALF_WIDTH
                    r = self._lattice_solve(e, stopped, e0, e_target, on_unreachable, start_step, demand, engine_on,
                                            band=(near - half, near + half), offsets=offsets, keep=keep)
                    band = Band.USED
                except (_BandMiss, InfeasibleError) as miss:   # the whole lattice decides
                    band, band_reason = Band.FALLBACK, str(miss)
        if r is None:
            r = self._lattice_solve(e, stopped, e0, e_target, on_unreachable, start_step, demand, engine_on,
                                    offsets=offsets, keep=keep)
        return r, e, band, reused, band_reason

    def _resolve_tails(self, e: "LatticeEdges", r: "_LatticeResult", stopped, start_step: int, engine_on: bool,
                       band: Band):
        """Solve phase 2, tail re-solves. After an extra edge the state lies between nodes and the
        cost-to-go is interpolated. Where the cost-to-go jumps between two nodes (one more engine start
        needed below a threshold, typically near the end of the trip), the interpolation misjudges it and
        the path pays for it: the rest of the trip is re-solved from the state a little before such a
        step, with the lattice anchored there, and kept if it costs less. Returns (result, (result with
        its leftover spent, J spent) or None if not yet made, re-solves tried)."""
        tails = 0
        done = None         # r with its leftover spent: (result, J spent), when first needed
        while tails < MAX_TAIL_RESOLVES:
            jumps = np.flatnonzero(r.loss > TAIL_LOSS)
            if jumps.size == 0:
                break
            k_r = max(0, int(jumps[-1]) - TAIL_LOOKBACK)
            tails += 1
            te = e.slice(k_r)
            te = dataclasses.replace(te, xn=np.zeros_like(te.xn))   # on the nodes only
            on = bool(r.mode[k_r - 1] == MODE_HYBRID) if k_r > 0 else engine_on
            tail = None
            if band == Band.USED:      # a replan: the tail too in a band, around the path just found
                try:
                    tail = self._lattice_solve(te, stopped[k_r:], float(r.energy[k_r]), r.e_target, "nearest",
                                               start_step + k_r, None, on,
                                               band=(r.energy[k_r:] - BAND_HALF_WIDTH,
                                                     r.energy[k_r:] + BAND_HALF_WIDTH), tail=True)
                except (_BandMiss, InfeasibleError):
                    tail = None
            try:
                if tail is None:
                    tail = self._lattice_solve(te, stopped[k_r:], float(r.energy[k_r]), r.e_target, "nearest",
                                               start_step + k_r, None, on, tail=True)
            except InfeasibleError:
                break
            trial = r.copy()
            trial.splice(k_r, tail)
            if done is None:
                done = self._finished(e, r, engine_on)
            if not trial.energy[-1] >= r.e_target - TARGET_SLACK:
                break
            done_t = self._finished(e, trial, engine_on)
            if not np.sum(done_t[0].fuel) < np.sum(done[0].fuel) - TAIL_GAIN:
                break
            r, done = trial, done_t
        return r, done, tails

    def _assemble(self, e: "LatticeEdges", r: "_LatticeResult", done, demand: Demand, soc_final: float,
                  start_step: int, engine_on: bool, t_edges: float, tails: int, band: Band, band_reason: str,
                  reused: bool) -> Plan:
        """Solve phase 3, the plan: the path's leftover energy spent, status and message (a target
        adjusted, steps beyond the drivetrain), the statistics."""
        p, t = self.params, self.tables
        status, message = r.status, r.message
        soc_used = soc_final if r.status == STATUS_OK else r.energy[-1] / p.e_cap
        r, spent = done if done is not None else self._finished(e, r, engine_on)
        soc = r.energy / p.e_cap
        flags = e.flags
        if np.any(flags & (FLAG_BEYOND_DRIVETRAIN | FLAG_SPEED_BEYOND_TABLE)):
            status = STATUS_BEST_EFFORT if status == STATUS_OK else status
            n_bad = int(np.count_nonzero(flags & (FLAG_BEYOND_DRIVETRAIN | FLAG_SPEED_BEYOND_TABLE)))
            message = (message + "; " if message else "") + \
                f"{n_bad} step(s) demand more than the drivetrain/tables cover: planned as best effort"
        plan = Plan(solver=Solver.LTDP, start_step=start_step, dt=t.dt, gear=r.gear, mode=r.mode, t_ice=r.t_ice,
                    t_em=r.t_em, soc=soc, fuel=r.fuel, flags=flags, soc_target=soc_final,
                    soc_target_used=float(soc_used), status=status, message=message,
                    stats=PlanStats(sweep_s=r.sweep_s, edges_s=t_edges, nodes=r.nodes, edges_per_step=int(t.n_m),
                                    extra_edges_per_step=float(np.mean(e.xn)), extra_edges_used=r.extras_used,
                                    cone_nodes=r.cone_nodes, stored_rows=r.stored_rows, realise_retries=r.retries,
                                    cost_corrections=r.corrections, tail_resolves=tails, leftover_spent_j=spent,
                                    cost_to_go_kg=r.j_opt, band=band, band_reason=band_reason,
                                    reused_cost_to_go=reused,
                                    brake_below_table_steps=int(np.count_nonzero(flags & FLAG_BRAKE_BELOW_TABLE))),
                    power=np.asarray(demand.power, float), speed=np.asarray(demand.speed, float),
                    air_density=np.asarray(demand.air_density, float), value=r.value)
        return plan

    def _finished(self, e: "LatticeEdges", r: "_LatticeResult", engine_on: bool):
        """A copy of r with the energy it ends above its target spent; returns (the copy, J spent).
        engine_on: the engine's state before the path (its fuel holds the starts' fuel)."""
        c = r.copy()
        leftover = c.energy[-1] - max(c.e_target if c.status == STATUS_OK else c.energy[-1], self.params.e_min)
        if leftover <= 1.0:
            return c, 0.0
        engine = c.fuel - self.params.eng_start * engine_starts(c.mode, engine_on)
        spent = spend_leftover(e.power, e.speed, e.rho, c.gear, c.mode, c.t_ice, c.t_em, c.fuel, c.energy, leftover,
                               self.tables.dt, self.params, e.bat, engine)
        return c, spent

    def _start_node(self, e0: float, o0: float, n_base: int) -> float:
        """Node position of battery energy e0 (J) at a boundary whose lattice offset is o0 (a node if within
        NODE_EPS of one)."""
        y = e0 / self.tables.energy_step - o0 - n_base
        return float(round(y)) if abs(y - round(y)) < NODE_EPS else y

    def _warm_start(self, e: "LatticeEdges", e0: float, e_target: float, K: int, offsets, near):
        """(kept solve, its row of this solve's first step, start node position) if the kept cost-to-go is
        that of the rest of this trip (same route, lattice, target and buffers), holds e0 (J) off its
        band's edges and its band is centred within KEPT_BAND_DRIFT of near (J per step boundary); else
        None."""
        kp = self._kept
        if kp is None or kp.gen != self._gen or offsets is None or e.origin is None or e.origin is not kp.origin:
            return None
        i = e.k0 - kp.edges.k0
        if not 0 <= i < kp.lattice.K or kp.lattice.K - i != K or abs(e_target - kp.e_target) > 1e-6 \
                or not np.array_equal(offsets, kp.q[i:]):
            return None
        if kp.centre is not None and not np.max(np.abs(near - kp.centre[i:])) <= KEPT_BAND_DRIFT:
            return None
        y0 = self._start_node(e0, kp.q[i] - math.floor(kp.q[i]), kp.n_base)
        lo, hi = kp.win[0][i], kp.win[1][i]
        if kp.full is not None:         # off the band's edges (where they are not the SOC window's)
            lo = lo + BAND_MARGIN if lo > kp.full[0][i] else lo
            hi = hi - BAND_MARGIN if hi < kp.full[1][i] else hi
        lat = kp.lattice
        if not (lo <= y0 <= hi and lat.cone_lo[i] <= math.floor(y0) and math.ceil(y0) <= lat.cone_hi[i]):
            return None
        return kp, i, y0

    def _place(self, e: "LatticeEdges", e0: float, e_target: float, K: int, z0: int, n_base: int, band, offsets,
               keep: bool, tail: bool, warm) -> "_Placed":
        """Where a lattice solve runs (see _lattice_solve): the kept lattice from the warm start's node, or
        the route's lattice `offsets` if the start has a node on both sides there, else the lattice
        through the start (then not kept); the band narrowed onto it (_BandMiss if it misses the start)."""
        p, t = self.params, self.tables
        de, start = t.energy_step, p.eng_start
        full_lo = full_hi = None
        if warm is not None:
            kp, i, j0 = warm
            q, y_target = kp.q[i:], kp.y_target
            o = q - np.floor(q)
            d_off = kp.lattice.d_off[i:]
            win_lo, win_hi = kp.win[0][i:], kp.win[1][i:]
            if kp.full is not None:
                band = True
                full_lo, full_hi = kp.full[0][i:], kp.full[1][i:]
            lattice = LatticeView(kp.lattice, i, j0, z0)
        else:
            def place(q):   # moving lattice: node n of boundary k at E = (n + n_base + o_k) de
                base = np.floor(q)
                o = q - base
                return (base, o, (np.ceil(p.e_min / de - o - NODE_EPS) - n_base).astype(np.int64),
                        (np.floor(p.e_max / de - o + NODE_EPS) - n_base).astype(np.int64))
            j0 = None
            if offsets is not None:
                q = offsets
                base, o, win_lo, win_hi = place(q)
                j0 = self._start_node(e0, o[0], n_base)
                if not (win_lo[0] <= math.floor(j0) and math.ceil(j0) <= win_hi[0]):
                    j0 = None       # no node on one side of the start (within a node of the window's bounds)
            if j0 is None:          # the lattice through the start
                q = lattice_offsets(e.shift, e0, de)
                base, o, win_lo, win_hi = place(q)
                j0, keep = math.floor(e0 / de) - n_base, False     # (not the route's lattice: not kept)
            c = (base[1:] - base[:-1]).astype(np.int64)
            if band is not None:
                full_lo, full_hi = win_lo, win_hi
                win_lo = np.maximum(win_lo, (np.ceil(band[0] / de - o - NODE_EPS) - n_base).astype(np.int64))
                win_hi = np.minimum(win_hi, (np.floor(band[1] / de - o + NODE_EPS) - n_base).astype(np.int64))
                if not (win_lo[0] <= math.floor(j0) and math.ceil(j0) <= win_hi[0]) or np.any(win_lo > win_hi):
                    raise _BandMiss("the band misses the start or closes")
            d_off = (c - t.m_min).astype(np.int64)
            y_target = e_target / de - o[K] - n_base       # the target as a fractional node position at step K
            lattice = Lattice(e.cost, e.xn, e.xim, e.xcost_sweep, e.cost_e, d_off, win_lo, win_hi, j0, z0, start,
                              self.cost_to_go_bytes, self._tail_buffer if tail else self._buffer, (e.im_lo, e.im_hi),
                              e.cols, spread=0 if tail else VALUE_SPREAD)
        return _Placed(lattice, q, o, d_off, (win_lo, win_hi), (full_lo, full_hi), y_target, keep, band)

    def _lattice_solve(self, e: "LatticeEdges", stopped, e0: float, e_target: float, on_unreachable: str,
                       start_step: int, demand, engine_on: bool = False, band=None, offsets=None, keep=False,
                       tail=False, warm=None) -> "_LatticeResult":
        """One sweep-and-follow from battery energy e0 (J) to e_target (J), on the lattice `offsets`
        (lattice_offsets; default: a node at e0); engine_on: the engine's state before the first step
        (matters with a cost per start). band: (low, high) battery energy (J) per step boundary: search
        only there; _BandMiss where that cannot be the whole lattice's answer. keep: keep the cost-to-go
        for replans on the same lattice (if all its rows are stored); tail: a tail re-solve (its own small
        buffers). warm: from _warm_start: follow the kept cost-to-go from e0 instead of sweeping (e: the
        kept solve's edges from there on; NeedsSweep or _BandMiss where that cannot stand for a sweep).

        Phases: the placement (_place); sweep and follow; an unreachable target re-solved to the nearest;
        the realise loop (an edge with no exact realisation dropped, a realised edge dearer than its
        table cost corrected, each followed by a new sweep); the band's verdict and the kept cost-to-go;
        the result. The loop's retries share the lattice, its path buffers and the edge costs they
        change (copied once, `own`), which is why they stay in one function (~120 lines)."""
        p, t = self.params, self.tables
        K = e.cost.shape[0]
        de = t.energy_step
        two = e.cost_e.shape[0] > 0
        z0 = 1 if engine_on else 0
        start = p.eng_start
        n_base = math.floor(p.e_min / de) - LATTICE_PAD_BELOW
        N = math.ceil(p.e_max / de) - n_base + LATTICE_PAD_ABOVE
        pl = self._place(e, e0, e_target, K, z0, n_base, band, offsets, keep, tail, warm)
        lattice, q, o, d_off, y_target, keep, band = pl.lattice, pl.q, pl.o, pl.d_off, pl.y_target, pl.keep, pl.band
        (win_lo, win_hi), (full_lo, full_hi) = pl.win, pl.full

        def own():      # the edge costs are about to change: on this solve's own copy
            if not e.owned:
                e.cost, e.cost_e, e.owned = e.cost.copy(), e.cost_e.copy(), True
                lattice.cost, lattice.cost_e = e.cost, e.cost_e
        cone_lo, cone_hi = lattice.cone_lo, lattice.cone_hi
        r = _LatticeResult(K, e_target, N)
        # the value window: only for a plan's own path (a tail re-solve's path is spliced into it)
        n_win = 0 if tail else K + 1
        v_base = np.zeros(n_win, np.int64)
        v_on = np.empty((n_win, VALUE_OFFSETS.size))
        v_off = np.empty((n_win, VALUE_OFFSETS.size)) if two else v_on
        window = (VALUE_OFFSETS, v_base, v_on, v_off)
        path_im = np.empty(K, np.int64)
        path_x = np.empty(K, np.int64)
        path_y = np.empty(K + 1)
        path_on = np.empty(K, np.int64)
        path_v = np.empty(K + 1)
        target = y_target
        soc0 = e0 / p.e_cap

        def sweep(target, penalty):
            return lattice.sweep(target, penalty)

        def follow(target, penalty):
            return lattice.follow(target, penalty, path_im, path_x, path_y, path_on, path_v, window)

        # The final-SOC target is a penalty (SHORTFALL_PENALTY per node short, far above any fuel
        # difference), not a hard constraint: with a hard one, a state between a node that meets the
        # target and one that does not would count as failing it, and near the end of a trip, where the
        # cost-to-go is steep, the path would keep a node or more of battery unused.
        penalty = SHORTFALL_PENALTY
        ts = time.perf_counter()
        j_opt, k_bad = sweep(target, penalty) if warm is None else (0.0, -1)
        r.sweep_s += time.perf_counter() - ts
        if k_bad >= 0:
            where = (f" (power {demand.power[k_bad] / 1e3:.1f} kW at {demand.speed[k_bad] * 3.6:.1f} km/h)"
                     if demand is not None else "")
            raise _WindowInfeasible(f"no feasible edge at step {start_step + k_bad}{where} within the SOC window")
        if not np.isfinite(j_opt):
            raise _WindowInfeasible(f"no feasible plan from SOC {soc0:.4f} over {K} steps")
        k_fail = follow(target, penalty)
        followed = True          # the path of the current sweep is in path_* already
        if warm is not None:
            j_opt = path_v[0]
        if k_fail < 0 and path_y[-1] < y_target - REACH_EPS:
            # the target is out of reach: the path ends as high as it can (the penalty rules). Re-solve to
            # that end so that the cost-to-go of the states that matter is fuel, at full float32 resolution.
            lo_soc = (cone_lo[K] + n_base + o[K]) * de / p.e_cap
            target = path_y[-1] - REACH_EPS
            reach = (lo_soc, (target + n_base + o[K]) * de / p.e_cap)
            msg = (f"final SOC target {e_target / p.e_cap:.4f} is unreachable from SOC {soc0:.4f} over "
                   f"{K} steps: reachable final SOC is [{reach[0]:.4f}, {reach[1]:.4f}]")
            if on_unreachable != "nearest":
                raise InfeasibleError(msg, reachable=reach)
            r.status = STATUS_TARGET_ADJUSTED
            r.e_target = (target + n_base + o[K]) * de
            r.message = msg + f"; planned to {reach[1]:.4f}"
            ts = time.perf_counter()
            j_opt, _ = sweep(target, penalty)
            r.sweep_s += time.perf_counter() - ts
            followed = False
        while True:
            if not followed:
                k_fail = follow(target, penalty)
            followed = False
            if k_fail >= 0:
                raise InfeasibleError(f"no feasible edge from the planned state at step {start_step + k_fail}")
            pos = path_y[:-1] + d_off - path_y[1:]            # column index of each step's edge
            path_de = (t.m_min + pos) * de + e.shift
            k_fail = realise_path(e.power, e.speed, stopped, e.rho, e.irho, e.frho, e.ip, e.fp, e.iv, e.fv, t.gear,
                                  e.allow, t.m_min, de, t.dt, p, e.bat, path_de, path_x, path_on, e.xgear, e.xte, e.xtm,
                                  e.xcost, r.gear, r.mode, r.t_ice, r.t_em, r.fuel, *self._realised(start_step + K),
                                  start_step)
            if k_fail >= 0:
                # the edge has no exact realisation: drop it and solve again
                r.retries += 1
                if r.retries > MAX_REALISE_RETRIES:
                    raise InfeasibleError(f"could not realise the plan exactly at step {start_step + k_fail}")
                own()
                (e.cost_e if path_on[k_fail] == 0 else e.cost)[k_fail, path_im[k_fail]] = np.inf
            else:
                # a realised edge dearer than the cost the sweep used misled it: correct and solve again
                lat = np.flatnonzero((path_im >= 0) & (path_on != 0))   # engine-on lattice edges (cost)
                used = e.cost[lat, path_im[lat]]
                real = r.fuel[lat] + e.price[lat] * path_de[lat]         # as the sweep prices it
                bad = lat[real > used + np.maximum(COST_TOLERANCE, COST_TOLERANCE_REL * np.abs(used))]
                if bad.size == 0 or r.corrections >= MAX_COST_CORRECTIONS:
                    break
                r.corrections += 1
                own()
                e.cost[bad, path_im[bad]] = r.fuel[bad] + e.price[bad] * path_de[bad]
            ts = time.perf_counter()
            j_opt, _ = sweep(target, penalty)
            r.sweep_s += time.perf_counter() - ts
            if not np.isfinite(j_opt):
                raise InfeasibleError(f"no feasible plan from SOC {soc0:.4f} over {K} steps")
        if band is not None:
            if r.status != STATUS_OK:
                raise _BandMiss("no plan to the target inside the band")
            touch = np.flatnonzero(((win_lo > full_lo) & (path_y <= win_lo + BAND_MARGIN))
                                   | ((win_hi < full_hi) & (path_y >= win_hi - BAND_MARGIN)))
            if touch.size and not self._trust:     # (a trust region: it may)
                raise _BandMiss(f"the path touches the band at step {start_step + int(touch[0])}")
        if keep and r.status == STATUS_OK and r.retries == 0 and r.corrections == 0 and lattice.stored_rows == K:
            self._kept = _Kept(e.origin if e.origin is not None else e, e, lattice, q, n_base, y_target, e_target,
                               (win_lo, win_hi), (full_lo, full_hi) if band is not None else None,
                               0.5 * (band[0] + band[1]) if band is not None else None, self._gen)
        r.energy[:] = (path_y + n_base + o) * de
        if n_win:
            r.value = ValueWindow(base=(v_base + n_base + o) * de, offsets=VALUE_OFFSETS * de, on=v_on,
                                  off=v_off if two else None)
        priced = r.fuel + e.price * path_de        # the fuel as the sweep prices it
        if two:
            path_losses(path_v, priced, r.loss, path_on, z0, start)
            r.fuel += start * engine_starts(r.mode, engine_on)   # each start's fuel, in its step
        else:
            path_losses(path_v, priced, r.loss)
        r.j_opt = float(j_opt)
        r.extras_used = int(np.sum(path_x >= 0))
        r.cone_nodes = int(np.sum(cone_hi - cone_lo + 1))
        r.stored_rows = lattice.stored_rows
        return r


@dataclass
class _Placed:
    """A lattice solve's placement (LookupDP._place): the lattice (or the kept one's view), its offsets q
    and fractional parts o per step boundary, the edge column offsets, the window (low, high node per
    boundary) and, with a band, the window without it; the target as a node position, whether the
    cost-to-go is kept, the band (True: the kept solve's)."""

    lattice: object
    q: np.ndarray
    o: np.ndarray
    d_off: np.ndarray
    win: tuple
    full: tuple
    y_target: float
    keep: bool
    band: object


class _WindowInfeasible(InfeasibleError):
    """No path within the SOC window (a step's edges all lead out of it, or none reaches the end)."""


class _BandMiss(Exception):
    """A band search that cannot stand for the whole lattice (the solve falls back to it)."""


class _LatticeResult:
    """A path of one lattice solve, realised (arrays per step; energy per step boundary, J)."""

    def __init__(self, K: int, e_target: float, nodes: int):
        self.gear = np.empty(K, np.int64)
        self.mode = np.empty(K, np.int64)
        self.t_ice = np.empty(K)
        self.t_em = np.empty(K)
        self.fuel = np.empty(K)
        self.energy = np.empty(K + 1)
        self.loss = np.zeros(K)       # kg the forward pass lost against the cost-to-go at each step
        self.e_target = e_target
        self.status, self.message = STATUS_OK, ""
        self.retries = self.corrections = self.extras_used = self.cone_nodes = self.stored_rows = 0
        self.sweep_s = 0.0
        self.value = None             # ValueWindow of the path (not of a tail re-solve)
        self.j_opt = 0.0
        self.nodes = int(nodes)

    def copy(self) -> "_LatticeResult":
        c = _LatticeResult.__new__(_LatticeResult)
        c.__dict__.update({k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()})
        return c

    def splice(self, k0: int, tail: "_LatticeResult") -> None:
        """Replace the steps from k0 on by `tail` (solved from this path's state at k0)."""
        for name in ("gear", "mode", "t_ice", "t_em", "fuel", "loss"):
            getattr(self, name)[k0:] = getattr(tail, name)
        self.energy[k0:] = tail.energy
        self.retries += tail.retries
        self.corrections += tail.corrections
        self.sweep_s += tail.sweep_s
        if tail.status != STATUS_OK:
            self.status, self.message, self.e_target = tail.status, tail.message, tail.e_target
