"""The output channels every model computes: name -> unit (one list for both planes;
``bxopt.model.lagrange.assemble`` builds each model's ``out`` Function in this order)."""

from __future__ import annotations

#: Output channels: name -> unit. Forces are those ON the bird.
CHANNELS: dict[str, str] = {
    "theta": "rad",
    **{f"J{i}{c}": "m" for i in range(1, 6) for c in "xy"},
    **{n: "rad" for n in ("phi1", "phi2", "phi3", "phi4", "phi_e")},
    **{f"d{n}": "rad/s" for n in ("phi1", "phi2", "phi3", "phi4", "phi_e")},
    "V5x": "m/s", "V5y": "m/s",
    "F_toe_x": "N", "F_toe_y": "N", "F_toe_t": "N", "F_toe_n": "N",
    "F_body_x": "N", "F_body_y": "N", "M_body": "N m",
    "tau1": "N m", "tau2": "N m", "tau3": "N m", "tau4": "N m",
    "F_finger_x": "N", "F_finger_y": "N", "M_finger": "N m",
    "T": "J", "V": "J", "W_diss": "J", "W_in": "J", "P_in": "W", "P_diss": "W",
    "px": "kg m/s", "py": "kg m/s", "mom_res_x": "N", "mom_res_y": "N",
    "C_res": "m", "Cd_res": "m/s",
    "gap": "m", "N": "N", "F_fric": "N", "M_c": "N m", "v_slide": "m/s", "P_fric": "W", "contact": "1",
    **{f"J{i}{c}": "m" for i in range(1, 6) for c in "XYZ"},
}
