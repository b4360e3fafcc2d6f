"""Write inverter_loss_igbt_spwm.csv: the loss (W) of a two-level three-phase IGBT inverter over motor speed x
motor torque, for the paper's 80 kW / 400 N m machine on a 300 V battery, from the standard analytic loss
model of a sinusoidally modulated voltage-source inverter (see PROVENANCE.md, "inverter").

Not measured data: a model with stated parameters, for motor maps of the motor alone (the shipped ADVISOR
maps include their controller, so the shipped vehicles do not use it by default).

Per device, with peak phase current I, modulation index M (peak phase voltage over V_dc / 2) and power
factor cos(phi), each device conducting half a period:

    IGBT conduction   V_ce0 I (1/(2 pi) + M cos(phi) / 8) + r_ce I^2 (1/8 + M cos(phi) / (3 pi))
    diode conduction  V_f0  I (1/(2 pi) - M cos(phi) / 8) + r_f  I^2 (1/8 - M cos(phi) / (3 pi))
    switching         f_sw (E_on + E_off) and f_sw E_rr, scaled by (I / pi) / I_ref and V_dc / V_ref

(the mean of a switched energy linear in current over a half sine is I / pi). Six IGBTs and six diodes, plus
the gate drive and control board. The phase current and voltage come from a non-salient PM machine,
T = 1.5 p psi i_q, with field weakening (i_d < 0) where the voltage would exceed V_dc / sqrt(3) (space-vector
modulation's linear limit). Motoring and generating differ only where the IGBT and diode parameters do
(cos(phi) changes sign); the table holds the larger of the two, as the motor maps are symmetric in torque.

Usage: python config/maps/make_inverter_loss.py   (rewrites the CSV next to this file)
"""
from pathlib import Path

import numpy as np
import yaml

HERE = Path(__file__).resolve().parent

# Operating point of the inverter (the paper's pack, Table I) and its switching
V_DC = 300.0           # V, DC link (the battery's open-circuit voltage)
F_SW = 10e3            # Hz, switching frequency
P_AUX = 20.0           # W, gate drivers and control board
# Devices: a 650 V trench / field-stop IGBT module class of 400-600 A at 125 C junction (assumed values of
# that class, not one part's datasheet)
V_CE0, R_CE = 0.85, 1.9e-3          # V, ohm: IGBT on-state threshold and slope
V_F0, R_F = 0.95, 1.3e-3            # V, ohm: diode forward threshold and slope
E_ONOFF, E_RR = 25e-3, 7e-3         # J: IGBT turn-on + turn-off, diode recovery, at the reference below
I_REF, V_REF = 400.0, 300.0         # A, V: where the switching energies are given
# Machine: 4 pole pairs; magnet flux and inductance chosen so that 400 N m holds to ~1875 rpm at 300 V and
# 80 kW reaches 6000 rpm with field weakening (assumed)
POLE_PAIRS, PSI_M, L_S = 4, 0.16, 0.25e-3   # -, V s, H


def motor_axes():
    """The shipped motor map's scaled axes (rad/s, N m): on them the sum with the map needs no extra points."""
    veh = yaml.safe_load((HERE.parent / "vehicle.yaml").read_text())["motor"]
    rows = [ln for ln in (HERE / "motor_pm58_efficiency.csv").read_text().splitlines() if ln and ln[0] != "#"]
    torques = [float(c.split("@")[1][:-2]) * veh["torque_scale"] for c in rows[0].split(",")[2:]]
    speeds = [float(r.split(",")[0]) * veh["speed_scale"] for r in rows[1:]]
    return np.array(speeds), np.array(torques)



def phase_quantities(t, w):
    """Peak phase current (A), modulation index and power factor of the machine at torque t >= 0 (N m) and
    speed w >= 0 (rad/s), motoring."""
    we = POLE_PAIRS * w
    iq = t / (1.5 * POLE_PAIRS * PSI_M)
    v_max = V_DC / np.sqrt(3.0)
    idd = 0.0
    if we > 0.0 and we * np.hypot(PSI_M, L_S * iq) > v_max:
        room = (v_max / we) ** 2 - (L_S * iq) ** 2
        idd = (np.sqrt(max(room, 0.0)) - PSI_M) / L_S
    vd, vq = -we * L_S * iq, we * (PSI_M + L_S * idd)
    i_pk, v_pk = np.hypot(idd, iq), np.hypot(vd, vq)
    cos_phi = (vd * idd + vq * iq) / (v_pk * i_pk) if v_pk > 0.0 and i_pk > 0.0 else 1.0
    return i_pk, v_pk / (V_DC / 2.0), cos_phi


def inverter_loss(i_pk, m, cos_phi):
    """Loss (W) of the whole inverter at peak phase current i_pk (A), modulation index m, power factor."""
    a, b = 1.0 / (2.0 * np.pi), m * cos_phi / 8.0
    c, d = 1.0 / 8.0, m * cos_phi / (3.0 * np.pi)
    igbt = V_CE0 * i_pk * (a + b) + R_CE * i_pk ** 2 * (c + d)
    diode = V_F0 * i_pk * (a - b) + R_F * i_pk ** 2 * (c - d)
    switching = F_SW * (E_ONOFF + E_RR) * (i_pk / np.pi) / I_REF * (V_DC / V_REF)
    return 6.0 * (igbt + diode + switching) + P_AUX


def main() -> None:
    speeds, torques = motor_axes()
    loss = np.empty((speeds.size, torques.size))
    for i, w in enumerate(speeds):
        for j, t in enumerate(torques):
            i_pk, m, cos_phi = phase_quantities(t, w)
            # the larger of motoring (cos_phi) and generating (-cos_phi)
            loss[i, j] = max(inverter_loss(i_pk, m, cos_phi), inverter_loss(i_pk, m, -cos_phi))
    lines = [
        "# Loss (W) of a two-level three-phase IGBT inverter over motor speed (rad/s, rows) x motor torque",
        "# (N m, columns; the same for generating), 300 V DC link, 10 kHz. Not measured: generated by",
        "# make_inverter_loss.py from the standard analytic conduction + switching loss model of a sinusoidally",
        "# modulated inverter, with assumed device and machine parameters (see PROVENANCE.md, 'inverter').",
        "# For motor maps of the motor alone: the shipped maps include their controller.",
        "speed_rad_s," + ",".join(f"loss_w@{float(t)!r}nm" for t in torques),
    ]
    for w, row in zip(speeds, loss):
        lines.append(f"{float(w)!r}," + ",".join(f"{x:.2f}" for x in row))
    (HERE / "inverter_loss_igbt_spwm.csv").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
