"""The terms of a backend's `contract`: the cases and bounds `trhbench.testing.check_backend` runs it on.

A backend class claims its contract as a class attribute, one entry per check of
`trhbench.testing.contract` (an empty list where a check does not apply, with a comment saying why;
`unshipped` is one case):

    contract = {"arc": [case, ...], "propped": [...], "propped_friction": [...], "unshipped": case}

Keys of every case: settings (engine settings, default {}), quick (the backend's quick settings
first, default False), xfail (why the case is known to fail: it must fail). The checks but unshipped
take scenario, the keywords of `trhbench.testing.contract.scenario`: finger (a dict of [finger]
fields), moment (a quantity string, a schedule table (`ramp`), or (function of the finger, ramp time
[s])), duration [s], interval [s], zeta (default the spec's 0.2), load ("weight": gravity on and no
moment), box ((size, position) of one obstacle), friction (its Coulomb coefficient). The bounds:

arc : tip (relative tip-angle error), tip_position (tip within this x L of the arc's tip), shape
    (every point within this x L of the arc point at its arclength), radial (every point's distance
    from the arc's centre within this relative error of the radius), curvature (relative error of
    the centreline's discrete curvature against theta / L)
propped : force (relative error of -F_z), contact (range of a [m from the clamp], default L),
    tangential (|F_x|, |F_y| over |F_z|, or SLOPE), tip_held (|z_tip| [m])
propped_friction : the keys of propped on a `knife` (tangential default: the Coulomb cone), or
    unsupported (regex of the refusal)
unshipped : unsupported (regex of the refusal) or note (text a note must contain)
"""
from __future__ import annotations

COMMON = {"settings", "quick", "xfail"}
SCENARIO = {"finger", "moment", "duration", "interval", "zeta", "load", "box", "friction"}
KEYS = {  # the bounds and options each check reads, besides COMMON
    "arc": {"scenario", "tip", "tip_position", "shape", "radial", "curvature"},
    "propped": {"scenario", "force", "contact", "tangential", "tip_held"},
    "propped_friction": {"scenario", "force", "contact", "tangential", "unsupported"},
    "unshipped": {"unsupported", "note"},
}
REQUIRED = {"arc": {"scenario", "tip"}, "propped": {"scenario", "force", "tangential"},
            "propped_friction": {"scenario"}, "unshipped": set()}

SLOPE = "slope"  # a tangential bound: 1.05 x the default finger's tip slope under its weight (the checker computes it)

BOX_13 = (("40 mm", "40 mm", "20 mm"), ("115 mm", "0 mm", "-13.001 mm"))  # top 1 um under the finger
BOX_8 = (("10 mm", "40 mm", "10 mm"), ("105 mm", "0 mm", "-8.001 mm"))  # edge where the tip rounds off
KNIFE_BOX = (("2 mm", "40 mm", "10 mm"), ("72.5 mm", "0 mm", "-7.501 mm"))  # top 1 um under a 5 mm finger
KNIFE_CONTACT = (0.0715, 0.0735)  # (m) the edge's extent from the clamp


def ramp(value: str, ramp_s: float, end_s: float) -> str:
    """A moment schedule: 0 at t = 0, `value` from ramp_s to end_s [s]."""
    return f'{{ times = [0.0, {ramp_s}, {end_s}], values = ["0 N*m", "{value}", "{value}"] }}'


def arc_tip_moment(theta: float):
    """The moment [N*m] that bends the scenario's finger into an arc of tip angle theta [rad]."""
    return lambda f: f"{f.bending_stiffness * theta / f.length} N*m"


def sink_moment(depth_m: float):
    """The moment [N*m] whose free tip would sink depth_m = M L^2 / (2 EI) [m]: small deflection."""
    return lambda f: f"{2 * f.bending_stiffness * depth_m / f.length**2} N*m"


def knife(duration=0.6, zeta=1.0, finger=(), box=KNIFE_BOX, **kw) -> dict:
    """Scenario keywords of propped_friction: a 2 mm edge at a = 72.5 mm, its top 1 um under an
    80 mm x 5 mm finger.

    Not the default 100 mm x 6 mm finger, which every setting was chosen on; the edge lies between the
    nodes of 16- and 8-element beams (5 and 10 mm apart). The moment, ramped over 0.1 s, would sink
    the free tip M L^2 / (2 EI) = 2.6 mm: small deflection. Coulomb slip at the finger's face (h / 2
    under its axis) adds the couple mu R h / 2, so R is 1 / (1 + 3 mu h / (4 a)), 1.5 %, under
    3 M / (2 a) where the face slides; within the 3 % bound.
    """
    finger = {"length": '"80 mm"', "thickness": '"5 mm"', **dict(finger)}
    return dict(finger=finger, moment=ramp("0.5 mN*m", 0.1, 1.0), box=box, friction=0.3, duration=duration,
                zeta=zeta, **kw)
