"""LT-DP online: shortest path over the battery-energy lattice with table edges, paper section 3.2.

For each step the wheel power and speed (eq. 30-33) are rounded to the table grid (eq. 34), the edge
costs are one row of the fuel table (eq. 35-36) and the lattice offset E_shift is corrected for the
rounding error (eq. 37-38). Because every edge of a step changes the battery energy by
m * energy_step + E_shift(k), the nodes of step k+1 are the nodes of step k moved by E_shift(k): the
lattice moves with the cumulative shift, every edge lands exactly on a node and no cost-to-go
interpolation is needed. The sweep is a min-plus convolution per step, restricted to the nodes
reachable from the start (the forward cone) and to the usable SOC window.
"""
from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from .errors import InfeasibleError
from .model import MODE_ELECTRIC, MODE_HYBRID, MODE_STANDSTILL, Params, request_torques
from .power_demand import Demand
from .setpoints import (FLAG_BEYOND_DRIVETRAIN, FLAG_BRAKE_BELOW_TABLE, FLAG_SPEED_BEYOND_TABLE,
                        STATUS_BEST_EFFORT, STATUS_OK, STATUS_TARGET_ADJUSTED, Plan)
from .tables import Tables


def check_soc(params: Params, soc_initial: float, soc_final: float) -> None:
    """Raise InfeasibleError unless both SOCs are finite and inside the usable window."""
    lo, hi = params.e_min / params.e_cap, params.e_max / params.e_cap
    for name, s in (("initial SOC", soc_initial), ("final SOC target", soc_final)):
        if not (isinstance(s, (int, float)) and math.isfinite(s)):
            raise InfeasibleError(f"{name} must be a finite number, got {s!r}")
        if not lo - 1e-12 <= s <= hi + 1e-12:
            raise InfeasibleError(f"{name} {s:g} is outside the usable window [{lo:g}, {hi:g}]")


PAD_EXTRA = 4


# No fastmath: +inf marks infeasible edges and nodes, and fastmath would assume it never occurs.
@njit(cache=True, nogil=True)
def lattice_sweep(cost, d_off, win_lo, win_hi, j0, target_lo, penalty, J, pad, cone_lo, cone_hi):
    """Backward min-plus sweep on the moving lattice.

    cost[k, im]: edge fuel (kg, +inf infeasible); the successor of node j at step k via edge im is
    j + d_off[k] - im. win_lo/win_hi[k]: node range inside the SOC window; target_lo: first terminal
    node meeting the final-SOC target; terminal nodes below it cost `penalty` per node of shortfall
    (+inf: a hard constraint). J[k, pad + j] receives the cost-to-go; every entry outside the forward
    cone (cone_lo/hi, filled here) is +inf, which is what lets the inner loop run without bounds
    checks, four edges at a time. Returns (cost-to-go at j0, first step whose cone is empty or -1).
    """
    K, n_m = cost.shape
    W = J.shape[1]
    cone_lo[0] = j0
    cone_hi[0] = j0
    for k in range(K):
        im_lo = -1
        im_hi = -1
        for im in range(n_m):
            if cost[k, im] < np.inf:
                if im_lo < 0:
                    im_lo = im
                im_hi = im
        if im_lo < 0:
            return np.inf, k
        lo = max(cone_lo[k] + d_off[k] - im_hi, win_lo[k + 1])
        hi = min(cone_hi[k] + d_off[k] - im_lo, win_hi[k + 1])
        if lo > hi:
            return np.inf, k
        cone_lo[k + 1] = lo
        cone_hi[k + 1] = hi
    rowK = J[K]
    for x in range(W):
        rowK[x] = np.inf
    for j in range(cone_lo[K], cone_hi[K] + 1):
        rowK[pad + j] = 0.0 if j >= target_lo else penalty * (target_lo - j)
    for k in range(K - 1, -1, -1):
        lo_k = cone_lo[k]
        hi_k = cone_hi[k]
        n = hi_k - lo_k + 1
        row = J[k]
        for x in range(W):
            row[x] = np.inf
        nxt = J[k + 1]
        d = d_off[k]
        im_lo = 0
        while not cost[k, im_lo] < np.inf:
            im_lo += 1
        im_hi = n_m - 1
        while not cost[k, im_hi] < np.inf:
            im_hi -= 1
        dst = row[pad + lo_k: pad + hi_k + 1]
        im = im_lo
        # four edges per pass over the nodes: one load/store of the destination per four edges
        while im + 3 <= im_hi:
            c0 = cost[k, im]
            c1 = cost[k, im + 1]
            c2 = cost[k, im + 2]
            c3 = cost[k, im + 3]
            base = pad + lo_k + d - im - 3
            s = nxt[base: base + n + 3]
            for t in range(n):
                a = min(c0 + s[t + 3], c1 + s[t + 2])
                b = min(c2 + s[t + 1], c3 + s[t])
                dst[t] = min(dst[t], min(a, b))
            im += 4
        while im <= im_hi:
            c = cost[k, im]
            base = pad + lo_k + d - im
            s = nxt[base: base + n]
            for t in range(n):
                dst[t] = min(dst[t], c + s[t])
            im += 1
    return J[0, pad + j0], -1


@njit(cache=True, nogil=True)
def follow_path(cost, J, pad, d_off, j0, path_im, path_j):
    """Recover the optimal edges by re-evaluating each step against the stored cost-to-go."""
    K, n_m = cost.shape
    j = j0
    path_j[0] = j0
    for k in range(K):
        nxt = J[k + 1]
        best = np.inf
        bi = -1
        for im in range(n_m):
            c = cost[k, im]
            if c < np.inf:
                v = c + nxt[pad + j + d_off[k] - im]
                if v < best:
                    best = v
                    bi = im
        path_im[k] = bi
        j = j + d_off[k] - bi
        path_j[k + 1] = j


class LookupDP:
    """LT-DP solver bound to one set of tables (build once, solve many times).

    solve() plans from any step of a route, starting at a measured SOC, down to a final-SOC target.
    """

    def __init__(self, tables: Tables, params: Params, correct_power: bool = True,
                 correct_speed: bool = True):
        self.tables = tables
        self.params = params
        self.correct_power = correct_power
        self.correct_speed = correct_speed
        self._J = None
        t = tables
        self._p0 = float(t.power[0])
        self._dp = float(t.power[1] - t.power[0])
        self._dv = float(t.speed[1] - t.speed[0])
        # per speed: the highest power row with any feasible edge (for best-effort planning)
        feasible = np.isfinite(t.fuel).any(axis=2)
        self._top_row = np.array([np.flatnonzero(feasible[:, iv]).max() if feasible[:, iv].any() else -1
                                  for iv in range(len(t.speed))])

    def _buffer(self, rows: int, cols: int) -> np.ndarray:
        """Cost-to-go storage reused across solves (a fresh 90 MB array costs ~20 ms of page faults)."""
        buf = self._J
        if buf is None or buf.size < rows * cols:
            buf = self._J = np.empty((max(rows, 1), cols), np.float32)
        return buf.reshape(-1)[: rows * cols].reshape(rows, cols)

    @classmethod
    def from_config(cls, tables, params, solver_cfg):
        ld = solver_cfg["lookup_dp"]
        return cls(tables, params, ld["correct_power_rounding"], ld["correct_speed_rounding"])

    def warm_up(self, preallocate_steps: int = 0) -> None:
        """Compile / load the numba kernels and pre-fault the cost-to-go buffer for that many steps.

        Run once before the first real-time solve: the first touch of a ~90 MB buffer (1903 steps)
        costs as much as the solve itself.
        """
        t = self.tables
        n = 4
        v = np.full(n + 1, 10.0)
        from .power_demand import step_demand
        d = step_demand(v, np.zeros(n + 1), t.dt, self.params)
        mid = 0.5 * (self.params.e_min + self.params.e_max) / self.params.e_cap
        self.solve(d, mid, self.params.e_min / self.params.e_cap, on_unreachable="nearest")
        if preallocate_steps > 0:
            n = math.ceil(self.params.e_max / t.energy_step) - math.floor(self.params.e_min / t.energy_step) + 5
            cols = n + 2 * (t.n_m + PAD_EXTRA + 4)
            buf = self._buffer(preallocate_steps + 1, cols)
            buf.fill(np.inf)

    # -- eq. 34-39: lookups --------------------------------------------------------------------
    def edges(self, demand: Demand):
        """Per-step table indices, edge costs, lattice shifts and flags for a demand sequence."""
        t = self.tables
        K = demand.n_steps
        n_p, n_v = t.fuel.shape[:2]
        ip = np.rint((demand.power - self._p0) / self._dp).astype(np.int64)
        iv = np.rint(demand.speed / self._dv).astype(np.int64)
        flags = np.zeros(K, np.int64)
        below = ip < 0
        flags[below] |= FLAG_BRAKE_BELOW_TABLE
        ip[below] = 0
        fast = iv > n_v - 1
        flags[fast] |= FLAG_SPEED_BEYOND_TABLE
        iv[fast] = n_v - 1
        iv[(iv == 0) & ~demand.stopped] = 1  # creeping below half a speed step: first moving row
        iv[demand.stopped] = 0
        ip[demand.stopped] = int(round(-self._p0 / self._dp))
        top = self._top_row[iv]
        over = ip > top
        flags[over] |= FLAG_BEYOND_DRIVETRAIN
        ip[over] = np.maximum(top[over], 0)
        p_grid = t.power[ip]
        v_grid = t.speed[iv]
        e_p = np.where(demand.stopped | over, 0.0, demand.power - p_grid)   # eq. 37
        e_v = np.where(demand.stopped | (iv == 0) | fast, 0.0, demand.speed - v_grid)
        shift = t.e_shift[ip, iv].astype(np.float64)
        if self.correct_power:
            shift = shift + e_p * t.dedp[ip, iv]                       # eq. 38
        if self.correct_speed:
            shift = shift + e_v * t.dedv[ip, iv]
        cost = t.fuel[ip, iv]                                          # eq. 35-36, [K, n_m]
        return ip, iv, cost, shift, flags

    # -- the solve --------------------------------------------------------------------------
    def solve(self, demand: Demand, soc_initial: float, soc_final: float, start_step: int = 0,
              on_unreachable: str = "raise") -> Plan:
        """Plan demand's steps from soc_initial to at least soc_final.

        on_unreachable: "raise" (InfeasibleError with the reachable range) or "nearest" (plan to the
        nearest reachable final SOC and report status target_adjusted).
        """
        t0 = time.perf_counter()
        p, t = self.params, self.tables
        check_soc(p, soc_initial, soc_final)
        K = demand.n_steps
        if K < 1:
            raise InfeasibleError("nothing to plan: the route has no step left")
        ip, iv, cost, shift, flags = self.edges(demand)
        de = t.energy_step
        # moving lattice: E(k, n) = (n + o_k) de
        e0 = soc_initial * p.e_cap
        o = np.empty(K + 1)
        c = np.empty(K, np.int64)
        o[0] = e0 / de - math.floor(e0 / de)
        q0 = o[0]
        # cumulative form keeps rounding error from accumulating
        cum = np.concatenate([[0.0], np.cumsum(shift / de)])
        q = q0 - cum  # unwrapped offset
        base = np.floor(q)
        o = q - base
        c = (base[1:] - base[:-1]).astype(np.int64)
        n_base = math.floor(p.e_min / de) - 2
        N = math.ceil(p.e_max / de) - n_base + 3
        win_lo = (np.ceil(p.e_min / de - o - 1e-9) - n_base).astype(np.int64)
        win_hi = (np.floor(p.e_max / de - o + 1e-9) - n_base).astype(np.int64)
        j0 = math.floor(e0 / de) - n_base
        d_off = (c - t.m_min).astype(np.int64)
        e_target = soc_final * p.e_cap
        target_lo = int(math.ceil(e_target / de - o[K] - 1e-9) - n_base)
        # every read j + d_off - im (+3 for the unrolled loop) must stay inside the padded row
        pad = int(np.max(np.abs(d_off))) + t.n_m + PAD_EXTRA
        J = self._buffer(K + 1, N + 2 * pad)
        cone_lo = np.empty(K + 1, np.int64)
        cone_hi = np.empty(K + 1, np.int64)
        cost32 = np.ascontiguousarray(cost, dtype=np.float32)
        status, message = STATUS_OK, ""
        soc_used = soc_final
        args = (cost32, d_off, win_lo, win_hi, j0)
        bufs = (J, pad, cone_lo, cone_hi)
        t_sweep = time.perf_counter()
        j_opt, k_bad = lattice_sweep(*args, target_lo, np.inf, *bufs)
        t_sweep = time.perf_counter() - t_sweep
        if k_bad >= 0:
            raise InfeasibleError(f"no feasible edge at step {start_step + k_bad} "
                                  f"(power {demand.power[k_bad] / 1e3:.1f} kW at "
                                  f"{demand.speed[k_bad] * 3.6:.1f} km/h) within the SOC window")
        path_im = np.empty(K, np.int64)
        path_j = np.empty(K + 1, np.int64)
        if not np.isfinite(j_opt):
            # Lexicographic re-solve: a shortfall penalty far above any fuel difference finds the
            # highest reachable final node; then a hard re-solve to it gives the fuel-optimal path.
            lo_soc = (cone_lo[K] + n_base + o[K]) * de / p.e_cap
            _, _ = lattice_sweep(*args, target_lo, np.float32(100.0), *bufs)
            follow_path(cost32, J, pad, d_off, j0, path_im, path_j)
            j_end = int(path_j[-1])
            reach = (lo_soc, (j_end + n_base + o[K]) * de / p.e_cap)
            msg = (f"final SOC target {soc_final:.4f} is unreachable from SOC {soc_initial:.4f} over "
                   f"{K} steps: reachable final SOC is [{reach[0]:.4f}, {reach[1]:.4f}]")
            if on_unreachable != "nearest":
                raise InfeasibleError(msg, reachable=reach)
            j_opt, _ = lattice_sweep(*args, j_end, np.inf, *bufs)
            if not np.isfinite(j_opt):
                raise InfeasibleError(msg, reachable=reach)
            soc_used = reach[1]
            status, message = STATUS_TARGET_ADJUSTED, msg + f"; planned to {soc_used:.4f}"
        follow_path(cost32, J, pad, d_off, j0, path_im, path_j)
        gear = t.gear[ip, iv, path_im].astype(np.int64)
        fuel = t.fuel[ip, iv, path_im].astype(np.float64)
        t_ice = t.t_ice[ip, iv, path_im].astype(np.float64)
        t_em = t.t_em[ip, iv, path_im].astype(np.float64)
        mode = np.where(gear == 0, MODE_STANDSTILL, np.where(fuel > 0, MODE_HYBRID, MODE_ELECTRIC))
        # eq. 39, in its exact form: the rounding of P and v shifts the request torque; the motor
        # takes the difference so that T_ice + T_em equals the actual request.
        moving = gear > 0
        t_act = request_torques(demand.power, demand.speed, gear, p.ratios, p.r_wheel, p.eta_trans)
        t_ref = t.t_req_ref[ip, iv, np.maximum(gear - 1, 0)]
        t_em[moving] += (t_act - t_ref)[moving]
        soc = (path_j + n_base + o) * de / p.e_cap
        if np.any(flags & (FLAG_BEYOND_DRIVETRAIN | FLAG_SPEED_BEYOND_TABLE)):
            status = STATUS_BEST_EFFORT if status == STATUS_OK else status
            n_bad = int(np.count_nonzero(flags & (FLAG_BEYOND_DRIVETRAIN | FLAG_SPEED_BEYOND_TABLE)))
            message = (message + "; " if message else "") + \
                f"{n_bad} step(s) demand more than the drivetrain/tables cover: planned as best effort"
        plan = Plan(solver="lookup", start_step=start_step, dt=t.dt, gear=gear, mode=mode, t_ice=t_ice,
                    t_em=t_em, soc=soc, fuel=fuel, flags=flags, soc_target=soc_final,
                    soc_target_used=soc_used, status=status, message=message,
                    stats={"sweep_s": t_sweep, "nodes": int(N), "edges_per_step": int(t.n_m),
                           "cone_nodes": int(np.sum(cone_hi - cone_lo + 1)),
                           "brake_below_table_steps": int(np.count_nonzero(flags & FLAG_BRAKE_BELOW_TABLE))})
        plan.solve_seconds = time.perf_counter() - t0
        return plan
