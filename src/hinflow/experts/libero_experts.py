"""Scripted experts for the LIBERO tasks, reading privileged state from the robosuite env (`env.sim`).

Same waypoint follower and action space as the ManiSkill experts (translation, the task's allowed rotations,
gripper); OSC_POSE moves its target 5 cm per unit action.
"""
from __future__ import annotations

import numpy as np

from hinflow.experts.waypoints import CLOSED, OPEN, Waypoint

ACTION_SCALE = 0.05  # metres per unit action of OSC_POSE (output_max 0.05)


def _body(rs, name: str) -> np.ndarray:
    return np.array(rs.sim.data.body_xpos[rs.sim.model.body_name2id(name)], np.float64)


def tcp(rs) -> np.ndarray:
    robot = rs.robots[0]
    return np.array(rs.sim.data.site_xpos[robot.eef_site_id], np.float64)


HAND_HALF = np.array([0.035, 0.104])  # the Panda hand's half-extent in x and along the fingers (y), metres
HAND_ABOVE_TCP = 0.024  # the hand's underside above the TCP
BUTTER_SLACK = 0.015  # how far along the fingers the grasp may lie off the butter's centre (open fingers 8 cm, butter 4)


def _clear_of_neighbours(rs, body: str, centre: np.ndarray, grasp_z: float) -> float:
    """The offset along the finger axis (y, the hand's long side) within +-BUTTER_SLACK that keeps the hand furthest
    from the other objects' collision boxes around `centre` when it is down at `grasp_z`: the hand is 21 cm long
    and a tall neighbour within ~12 cm stops its descent (a milk carton, the basket's rim)."""
    d, m = rs.sim.data, rs.sim.model
    own = m.body_name2id(body)
    boxes = []
    for g in range(m.ngeom):
        b = m.geom_bodyid[g]
        if not (m.geom_contype[g] or m.geom_conaffinity[g]) or b == own or m.body_weldid[b] == 0:
            continue  # only movable objects: the table and fixtures are below the hand
        name = m.body_id2name(m.body_rootid[b]) or ""
        if name.startswith(("robot", "gripper", "mount")):
            continue
        half = np.abs(d.geom_xmat[g].reshape(3, 3)) @ m.geom_size[g] if m.geom_type[g] == 6 else np.full(3, m.geom_rbound[g])
        lo, hi = d.geom_xpos[g] - half, d.geom_xpos[g] + half
        if hi[2] > grasp_z + HAND_ABOVE_TCP and np.all(np.abs((lo[:2] + hi[:2]) / 2 - centre[:2]) < 0.3):
            boxes.append((lo, hi))

    def clearance(shift):
        hand_lo = centre[:2] + [0, shift] - HAND_HALF
        hand_hi = centre[:2] + [0, shift] + HAND_HALF
        gaps = [np.max(np.r_[lo[:2] - hand_hi, hand_lo - hi[:2]]) for lo, hi in boxes]
        return min(gaps, default=np.inf)

    shifts = np.linspace(-BUTTER_SLACK, BUTTER_SLACK, 7)
    best = max(shifts, key=lambda s: (clearance(s), -abs(s)))
    return float(best) if clearance(best) > clearance(0.0) else 0.0


def _butter_grasp(rs) -> np.ndarray:
    """Where the TCP grasps the butter (before the 5 mm above its centre): its centre, moved along the fingers
    away from tall neighbours."""
    b0 = _body(rs, "butter_1_main")
    return b0 + [0, _clear_of_neighbours(rs, "butter_1_main", b0, b0[2] + 0.005), 0]


BUTTER_LIFT = 0.2  # how high the butter is carried above where it rested (the randomised expert: 0.18-0.24)


def place_butter(rs, rng, diverse, grasp: np.ndarray | None = None):
    """grasp: the grasp point (default: the butter's, _butter_grasp); its height is the butter's at rest, which
    the lift and carry heights are measured from."""
    jitter = rng.uniform(-0.004, 0.004, 3) * [1, 1, 0] if diverse else np.zeros(3)
    lift = rng.uniform(0.18, 0.24) if diverse else BUTTER_LIFT
    b0 = _butter_grasp(rs) if grasp is None else np.asarray(grasp, np.float64)

    def basket():
        return _body(rs, "basket_1_main")

    return [
        Waypoint(lambda: b0 + [0, 0, 0.10] + jitter, OPEN, tol=0.01),
        Waypoint(lambda: b0 + [0, 0, 0.005] + jitter, OPEN, tol=0.006, speed=0.03),
        Waypoint(lambda: b0 + [0, 0, 0.005] + jitter, CLOSED, tol=1.0, hold=12),
        Waypoint(lambda: np.r_[b0[:2], b0[2] + lift], CLOSED, tol=0.02),
        Waypoint(lambda: np.r_[basket()[:2], b0[2] + lift], CLOSED, tol=0.015),
        Waypoint(lambda: basket() + [0, 0, 0.12], CLOSED, tol=0.015, speed=0.03),
        Waypoint(lambda: basket() + [0, 0, 0.12], OPEN, tol=1.0, hold=10),
        Waypoint(lambda: basket() + [0, 0, 0.22], OPEN, tol=0.02),
    ]


def _collision_geoms(rs, body: str) -> list[int]:
    m = rs.sim.model
    bid = m.body_name2id(body)
    return [g for g in range(m.ngeom) if m.geom_bodyid[g] == bid and (m.geom_contype[g] or m.geom_conaffinity[g])]


def _wrap_half_turn(a: float) -> float:
    """Angle in (-pi/2, pi/2]: a parallel-jaw grasp is the same after half a turn."""
    return float((a + np.pi / 2) % np.pi - np.pi / 2)


BOOK_GRASP_DEPTH = 0.025  # grasp this far below the book's top (the palm meets the book ~3 cm down)


def _book_geometry(rs):
    """The book's box centre and axes, its vertical extent and top, the caddy compartment's centre, and the height
    the book is carried at (its bottom well above the caddy's walls)."""
    g = _collision_geoms(rs, "black_book_1_main")[0]  # one box; the body origin is off its centre
    centre = rs.sim.data.geom_xpos[g].copy()
    axes = rs.sim.data.geom_xmat[g].reshape(3, 3).copy()
    half = rs.sim.model.geom_size[g]
    target = rs.sim.data.site_xpos[rs.sim.model.site_name2id("desk_caddy_1_left_contain_region")].copy()
    height = 2 * float(np.abs(axes[2] * half).sum())  # vertical extent of the (upright) box
    top = centre[2] + height / 2
    carry = target[2] + 0.15 + height - BOOK_GRASP_DEPTH
    return centre, axes, height, top, target, carry


def place_book(rs, rng, diverse):
    """The book stands on its spine: turn the fingers across its thickness, grasp it near the top, carry it
    upright over the caddy's left compartment and lower it in."""
    centre, axes, height, top, target, carry = _book_geometry(rs)
    left, right = (rs.sim.model.body_name2id(f"gripper0_{s}finger") for s in ("left", "right"))
    jitter = rng.uniform(-0.004, 0.004, 3) * [1, 1, 0] if diverse else np.zeros(3)
    # The fingers close along the line between them; the book's thickness lies along its box's x axis.
    want = float(np.arctan2(axes[1, 0], axes[0, 0]))

    def turn():
        between = rs.sim.data.body_xpos[left] - rs.sim.data.body_xpos[right]
        fingers = np.arctan2(between[1], between[0])
        return np.array([_wrap_half_turn(want - fingers) / 0.5])

    depth = BOOK_GRASP_DEPTH
    return [
        Waypoint(lambda: np.r_[centre[:2] + jitter[:2], top + 0.08], OPEN, tol=0.01, rotation=turn, hold=8),
        Waypoint(lambda: np.r_[centre[:2] + jitter[:2], top - depth], OPEN, tol=0.006, speed=0.03, rotation=turn),
        Waypoint(lambda: np.r_[centre[:2] + jitter[:2], top - depth], CLOSED, tol=1.0, hold=12),
        Waypoint(lambda: np.r_[centre[:2], carry], CLOSED, tol=0.02),
        # Across at <= 3.5 cm a step: the pinched book hangs from the fingers and swings out if carried fast.
        Waypoint(lambda: np.r_[target[:2], carry], CLOSED, tol=0.01, speed=0.035, max_steps=80),
        # Lower until the book's bottom reaches the compartment region's centre, then let go.
        Waypoint(lambda: np.r_[target[:2], target[2] + height - depth], CLOSED, tol=0.008, speed=0.02),
        Waypoint(lambda: np.r_[target[:2], target[2] + height - depth], OPEN, tol=1.0, hold=10),
        Waypoint(lambda: np.r_[target[:2], carry], OPEN, tol=0.02),
    ]


def _box_bounds(rs, body: str) -> tuple[np.ndarray, np.ndarray]:
    """World-aligned bounds of a body's box collision geoms (LIBERO's objects are boxes for collision)."""
    d, m = rs.sim.data, rs.sim.model
    gs = [g for g in _collision_geoms(rs, body) if m.geom_type[g] == 6]
    ext = [np.abs(d.geom_xmat[g].reshape(3, 3)) @ m.geom_size[g] for g in gs]
    lo = np.min([d.geom_xpos[g] - e for g, e in zip(gs, ext)], axis=0)
    hi = np.max([d.geom_xpos[g] + e for g, e in zip(gs, ext)], axis=0)
    return lo, hi


def _drawer_nudge(front: float, grip: np.ndarray) -> float:
    return max(0.0, front - (grip[1] - 0.125))  # the drawer front ends >= 12.5 cm short of the fingers


def hide_chocolate(rs, rng, diverse, nudge: float | None = None):
    """Nudge the open top drawer in a little (the hand is ~9 cm wide either side of the fingers and would hit its
    front panel reaching down for the pudding), pick the pudding, drop it into the drawer, push the drawer shut.
    nudge: how far to push the drawer in first (default: what the pudding's place takes)."""
    clo, chi = _box_bounds(rs, "chocolate_pudding_1_main")
    dlo, dhi = _box_bounds(rs, "wooden_cabinet_1_cabinet_top")  # the drawer, open towards +y
    grip = (clo + chi) / 2
    jitter = rng.uniform(-0.003, 0.003, 3) * [1, 0, 0] if diverse else np.zeros(3)
    x = (dlo[0] + dhi[0]) / 2
    front = dhi[1]
    opened = abs(float(rs.sim.data.qpos[rs.sim.model.get_joint_qpos_addr("wooden_cabinet_1_top_level")]))
    if nudge is None:
        nudge = _drawer_nudge(front, grip)
    push_z = dhi[2] - 0.008  # fingertips at the panel's top edge, so the hand passes over the cabinet's top
    above = dhi[2] + 0.1  # the carried pudding clears the drawer's sides
    drop_y = front - nudge - 0.06  # inside the part of the drawer still out of the cabinet

    def push_to(y, **kw):
        return Waypoint(lambda: np.r_[x, y, push_z], CLOSED, tol=0.008, speed=0.02, max_steps=60, patience=10, **kw)

    return [
        Waypoint(lambda: np.r_[x, front + 0.05, above], CLOSED, tol=0.015),
        Waypoint(lambda: np.r_[x, front + 0.05, push_z], CLOSED, tol=0.01),
        push_to(front - nudge),
        Waypoint(lambda: np.r_[x, front - nudge + 0.05, above], CLOSED, tol=0.02),
        Waypoint(lambda: np.r_[grip[:2], above] + jitter, OPEN, tol=0.01),
        Waypoint(lambda: grip + jitter, OPEN, tol=0.006, speed=0.03),
        Waypoint(lambda: grip + jitter, CLOSED, tol=1.0, hold=12),
        Waypoint(lambda: np.r_[grip[:2], above], CLOSED, tol=0.02),
        Waypoint(lambda: np.r_[x, drop_y, above], CLOSED, tol=0.015),
        Waypoint(lambda: np.r_[x, drop_y, dhi[2] + 0.02], CLOSED, tol=0.01, speed=0.03),
        Waypoint(lambda: np.r_[x, drop_y, dhi[2] + 0.02], OPEN, tol=1.0, hold=8),
        Waypoint(lambda: np.r_[x, drop_y + 0.08, above], CLOSED, tol=0.02),
        Waypoint(lambda: np.r_[x, front - nudge + 0.04, push_z], CLOSED, tol=0.01),
        push_to(front - opened - 0.02),
        Waypoint(lambda: np.r_[x, front - opened + 0.06, push_z + 0.03], CLOSED, tol=0.02),
    ]


def close_microwave(rs, rng, diverse):
    """Push the mug out of the door's sweep, then push the open door shut along its arc from the outside."""
    mlo, mhi = _box_bounds(rs, "white_yellow_mug_1_main")
    mug = (mlo + mhi) / 2
    m = rs.sim.model
    joint = m.joint_name2id("microwave_1_microjoint")
    hinge = np.array(rs.sim.data.xpos[m.jnt_bodyid[joint]], np.float64)  # the door's body origin is on the hinge
    dlo, dhi = _box_bounds(rs, "microwave_1_microdoorroot")
    corners = np.array([[x, y] for x in (dlo[0], dhi[0]) for y in (dlo[1], dhi[1])])
    tip = corners[np.argmax(np.linalg.norm(corners - hinge[:2], axis=1))]  # the door's free end
    length = float(np.linalg.norm(tip - hinge[:2]))
    opened = float(rs.sim.data.qpos[m.jnt_qposadr[joint]])  # radians, negative = open
    shift = rng.uniform(0.07, 0.09) if diverse else 0.08
    z_mug = mlo[2] + 0.05
    z_door = hinge[2]
    r = 0.75 * length  # push three quarters of the way out along the door
    start = float(np.degrees(np.arctan2(*(tip - hinge[:2])[::-1])))  # the door's direction now, world degrees
    shut = start - np.degrees(opened)  # ... and once closed (closing turns it counter-clockwise)

    def on_arc(deg, out=0.035):
        t = np.radians(deg)
        along, normal = np.array([np.cos(t), np.sin(t)]), np.array([-np.sin(t), np.cos(t)])
        return np.r_[hinge[:2] + r * along - out * normal, z_door]  # just outside the door, on the pushing side

    arc = [Waypoint(lambda d=deg: on_arc(d), CLOSED, tol=0.01, speed=0.02, max_steps=30, patience=10)
           for deg in np.linspace(start + 10, shut + 4, 8)]
    over_door = max(dhi[2] + 0.05, mhi[2] + 0.06)  # the hand's underside (2.4 cm above the TCP) clears the door
    return [
        # Behind the mug (the -x side): across above the open door first (on the straight way down the hand hit the
        # door's top edge where the mug stands near it, pushing the door half shut out of reach of the arc below),
        # then low, and push the mug along +x out of the door's sweep.
        Waypoint(lambda: np.r_[mlo[0] - 0.03, mug[1], over_door], CLOSED, tol=0.02),
        Waypoint(lambda: np.r_[mlo[0] - 0.03, mug[1], mhi[2] + 0.06], CLOSED, tol=0.015),
        Waypoint(lambda: np.r_[mlo[0] - 0.03, mug[1], z_mug], CLOSED, tol=0.01),
        Waypoint(lambda: np.r_[mlo[0] - 0.01 + shift, mug[1], z_mug], CLOSED, tol=0.008, speed=0.02, patience=10),
        Waypoint(lambda: np.r_[mlo[0] + shift - 0.04, mug[1], mhi[2] + 0.08], CLOSED, tol=0.02),
        # To the outside of the door's free end, then round the arc to closed.
        # (over the door's top edge: the fingertips hang below the TCP)
        Waypoint(lambda: np.r_[on_arc(start - 5, out=0.09)[:2], dhi[2] + 0.07], CLOSED, tol=0.02),
        Waypoint(lambda: on_arc(start - 5, out=0.09), CLOSED, tol=0.01),
        *arc,
        Waypoint(lambda: on_arc(shut + 4, out=0.08) + [0, 0, 0.05], CLOSED, tol=0.02),
    ]


# -- the experts started from any state (the oracle planner's) -------------------------------------------------
# Each builds its task's waypoints from the state now and reads from it the phase to start at (holding the object
# or not, over the target or not, lowered or not), so that from a state the expert itself passes through it goes
# on as the expert would. Holding is read from the fingers, not from contacts: closed on something (neither open
# nor shut) and still, with the object at the hand. None where no expert can go on: the object fell off the table.
HELD_OPENING = (0.01, 0.06)  # finger opening (m) while holding: open is ~0.08, closed on nothing ~0.001
FINGERS_STILL = 0.005  # m/s: each finger's speed once closed on an object (closing: ~0.1)
OVER = 0.015  # the hand this near above a grasp point (xy) is going down to it: the approach ends within 1 cm
MUG_CLEAR = 0.22  # the mug's centre this far along +x of the hinge is out of the door's way (pushed: >= 0.236 m
# over 27 of the expert's episodes, where they start: <= 0.199 m)


def _opening(rs) -> float:
    robot = rs.robots[0]
    q = rs.sim.data.qpos[robot._ref_gripper_joint_pos_indexes]
    return float(q[0] - q[1])


def _holds(rs, point: np.ndarray, near: float = 0.03) -> bool:
    """The fingers closed on something at `point`: between open and shut, and still (closing, they pass through
    that opening at ~0.1 m/s, and lifting then would leave the object behind)."""
    robot = rs.robots[0]
    still = np.abs(rs.sim.data.qvel[robot._ref_gripper_joint_vel_indexes]).max() < FINGERS_STILL
    return (HELD_OPENING[0] < _opening(rs) < HELD_OPENING[1] and still
            and float(np.linalg.norm(point - tcp(rs))) < near)


def _fingers_opening(rs) -> bool:
    robot = rs.robots[0]
    v = rs.sim.data.qvel[robot._ref_gripper_joint_vel_indexes]
    return float(v[0] - v[1]) > 2 * FINGERS_STILL


def _inside_xy(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    return bool(np.all(p[:2] > lo[:2]) and np.all(p[:2] < hi[:2]))


def place_butter_from_state(rs, rng):
    lo, _ = _box_bounds(rs, "butter_1_main")
    blo, bhi = _box_bounds(rs, "basket_1_main")
    if lo[2] < blo[2] - 0.05:  # the basket stands on the table: the butter is below its top
        return None
    s, hand, basket = _body(rs, "butter_1_main"), tcp(rs), _body(rs, "basket_1_main")
    rest_z = blo[2] + (s[2] - lo[2])  # the butter's centre height when it rests on the table
    if _holds(rs, s):
        wps = place_butter(rs, rng, False, grasp=np.r_[hand[:2], rest_z])
        if np.linalg.norm(hand[:2] - basket[:2]) < 0.015:  # over the basket: lower, or open once lowered
            return wps, (6 if hand[2] < basket[2] + 0.12 + 0.015 else 5)  # (lowered to within its 1.5 cm)
        return wps, (4 if hand[2] >= rest_z + BUTTER_LIFT - 0.02 else 3)  # carry at lift height; lift first
    grasp = _butter_grasp(rs)  # the clearance search over every geom: once per call
    wps = place_butter(rs, rng, False, grasp=grasp)
    if _inside_xy(s, blo, bhi) and lo[2] < bhi[2]:  # in the basket: back off
        return wps, 7
    if np.linalg.norm(hand[:2] - grasp[:2]) < OVER:  # over the grasp point: close once down at it, else go down
        return wps, (2 if abs(hand[2] - (grasp[2] + 0.005)) < 0.008 else 1)
    return wps, 0


def place_book_from_state(rs, rng):
    g = _collision_geoms(rs, "black_book_1_main")[0]
    lo, _ = _box_bounds(rs, "black_book_1_main")
    clo, chi = _box_bounds(rs, "desk_caddy_1_main")
    if lo[2] < clo[2] - 0.05:
        return None
    centre, _, height, top, target, carry = _book_geometry(rs)
    hand = tcp(rs)
    wps = place_book(rs, rng, False)
    grasp_z = top - BOOK_GRASP_DEPTH
    if _holds(rs, np.r_[centre[:2], grasp_z], near=0.02):
        if np.linalg.norm(hand[:2] - target[:2]) < 0.01:  # over the compartment: lower, or open once lowered
            return wps, (6 if hand[2] < target[2] + height - BOOK_GRASP_DEPTH + 0.012 else 5)
        return wps, (4 if hand[2] >= carry - 0.02 else 3)
    if _inside_xy(rs.sim.data.geom_xpos[g], clo, chi) and lo[2] < chi[2]:  # in the caddy: back off
        return wps, 7
    if np.linalg.norm(hand[:2] - centre[:2]) < OVER:
        return wps, (2 if abs(hand[2] - grasp_z) < 0.008 else 1)
    return wps, 0


def hide_chocolate_from_state(rs, rng):
    clo, chi = _box_bounds(rs, "chocolate_pudding_1_main")
    dlo, dhi = _box_bounds(rs, "wooden_cabinet_1_cabinet_top")
    if clo[2] < _box_bounds(rs, "table")[1][2] - 0.05:
        return None
    grip, hand = (clo + chi) / 2, tcp(rs)
    x, front = (dlo[0] + dhi[0]) / 2, dhi[1]
    push_z, above = dhi[2] - 0.008, dhi[2] + 0.1  # as hide_chocolate's
    drawer = float(rs.sim.data.qpos[rs.sim.model.get_joint_qpos_addr("wooden_cabinet_1_top_level")])  # < 0: out
    at_panel = abs(hand[2] - push_z) < 0.015 and abs(hand[0] - x) < 0.02  # where the hand pushes the drawer from

    def above_point(y):  # in the column the hand goes down to the panel in (a step off it would go back up)
        return np.linalg.norm(hand[:2] - [x, y]) < 0.02

    if _holds(rs, grip):
        wps = hide_chocolate(rs, rng, False, nudge=0.0)
        if np.linalg.norm(hand[:2] - [x, front - 0.06]) < 0.015:  # over the drop point: lower, or open once lowered
            return wps, (10 if hand[2] < dhi[2] + 0.02 + 0.012 else 9)
        return wps, (8 if hand[2] >= above - 0.02 else 7)
    if _inside_xy(grip, dlo, dhi) and clo[2] < dhi[2] + 0.01:  # in the drawer: push it shut, then back off
        wps = hide_chocolate(rs, rng, False, nudge=0.0)
        if drawer > 0.0:  # shut (LIBERO's closed range): back off
            return wps, len(wps) - 1
        if _fingers_opening(rs) and np.linalg.norm(hand[:2] - [x, front - 0.06]) < 0.03:
            return wps, 10  # letting go of it over the drop point: open all the way first
        if at_panel and hand[1] < front + 0.06:
            return wps, 13
        return wps, (12 if above_point(front + 0.04) else 11)
    nudge = _drawer_nudge(front, grip)
    if nudge > 0.015:  # the drawer still in the hand's way: push it in first
        wps = hide_chocolate(rs, rng, False)
        if at_panel and front - nudge - 0.01 < hand[1] < front + 0.06:
            return wps, 2
        return wps, (1 if above_point(front + 0.05) else 0)
    wps = hide_chocolate(rs, rng, False, nudge=0.0)
    if hand[2] < dhi[2] + 0.03 and abs(hand[0] - x) < 0.05 and front - 0.03 < hand[1] < front + 0.08:
        return wps, 3  # low at the drawer's front, where the nudge left it: up before going over to the pudding
    if np.linalg.norm(hand[:2] - grip[:2]) < OVER:
        return wps, (6 if abs(hand[2] - grip[2]) < 0.008 else 5)
    return wps, 4


def close_microwave_from_state(rs, rng):
    mlo, mhi = _box_bounds(rs, "white_yellow_mug_1_main")
    if mlo[2] < _box_bounds(rs, "table")[1][2] - 0.05:
        return None
    m = rs.sim.model
    joint = m.joint_name2id("microwave_1_microjoint")
    hinge = np.array(rs.sim.data.xpos[m.jnt_bodyid[joint]], np.float64)
    opened = float(rs.sim.data.qpos[m.jnt_qposadr[joint]])
    mug, hand = (mlo + mhi) / 2, tcp(rs)
    wps = close_microwave(rs, rng, False)
    if opened > -0.005:  # shut (LIBERO's closed range): back off
        return wps, len(wps) - 1
    if mug[0] - hinge[0] < MUG_CLEAR:  # push the mug out of the way first: down behind it, then along +x
        behind = np.r_[mlo[0] - 0.03, mug[1]]
        if abs(hand[2] - (mlo[2] + 0.05)) < 0.015 and hand[0] < mlo[0] and abs(hand[1] - mug[1]) < 0.02:
            return wps, 3
        if np.linalg.norm(hand[:2] - behind) < 0.02:  # over the place behind it: on the way down
            return wps, (1 if hand[2] > mhi[2] + 0.06 + 0.015 else 2)
        return wps, 0
    dlo, dhi = _box_bounds(rs, "microwave_1_microdoorroot")
    corners = np.array([[x, y] for x in (dlo[0], dhi[0]) for y in (dlo[1], dhi[1])])
    length = float(np.max(np.linalg.norm(corners - hinge[:2], axis=1)))
    if abs(hand[2] - hinge[2]) < 0.02 and abs(np.linalg.norm(hand[:2] - hinge[:2]) - 0.75 * length) < 0.04:
        return wps, 7  # on the door's arc: round it from the door's angle now
    if hand[2] < mhi[2] + 0.04 and np.linalg.norm(hand[:2] - mug[:2]) < 0.12:
        return wps, 4  # low beside the mug it pushed: up first
    approach = wps[6].target()  # beside the door's free end, at the door's height
    return wps, (6 if np.linalg.norm(hand[:2] - approach[:2]) < 0.02 else 5)  # on the way down to it, or over to it


EXPERTS = {  # keyed by TaskSpec.expert
    "place-butter": place_butter,
    "place-book": place_book,
    "hide-chocolate": hide_chocolate,
    "close-microwave": close_microwave,
}


# Experts that can start from any state a policy reaches (hinflow.planner.oracle), keyed like EXPERTS:
# rs, rng -> (waypoints, index to start at), or None where the task cannot be finished from the state.
FROM_STATE = {
    "place-butter": place_butter_from_state,
    "place-book": place_book_from_state,
    "hide-chocolate": hide_chocolate_from_state,
    "close-microwave": close_microwave_from_state,
}
