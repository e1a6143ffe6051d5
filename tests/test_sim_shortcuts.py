"""The kinematic model's shortcuts answer what PyBullet answers: the static broad phase, the
skipped closest-point queries, the culled IR rays and the lazily placed bodies."""

import math

import numpy as np
import pytest

from khepera._pybullet import pb
from khepera.sim import Simulation
from khepera.sim import kinematic as kin
from khepera.world import RAY_GROUP


def _babble(sim, steps, seed):
    rng = np.random.default_rng(seed)
    robot = sim.robot
    for i in range(steps):
        robot.set_speeds(*(int(v) for v in rng.integers(-20, 21, 2)))
        robot.advance(1.024 if i % 5 else 0.3)
        robot.read_proximity()
        if robot.blocked and i % 3 == 0:
            robot.place(*sim.free_point(rng, 0.06), rng.uniform(-math.pi, math.pi))


def test_static_broad_phase_is_pybullets(monkeypatch):
    calls = []
    original = kin._StaticBodies.overlapping

    def checked(self, x, y, half):
        got = original(self, x, y, half)
        hits = pb.getOverlappingObjects([x - half, y - half, -1.0], [x + half, y + half, 1.0],
                                        physicsClientId=self._cid_for_test) or []
        want = []
        for body, _ in hits:
            if body in self.ids and body not in want:
                want.append(body)
        assert got == want
        calls.append(bool(got))
        return got

    monkeypatch.setattr(kin._StaticBodies, "overlapping", checked)
    with Simulation("arena", "kinematic", seed=3) as sim:
        field = sim._backend._field
        field._cid_for_test = sim._cid
        _babble(sim, 300, 3)
        rng = np.random.default_rng(0)
        for _ in range(3000):  # and anywhere, at any size
            x, y = rng.uniform(-0.8, 0.8, 2)
            field.overlapping(x, y, rng.uniform(0.0, 0.4))
    assert len(calls) > 3000 and any(calls) and not all(calls)


def test_round_obstacles_are_discs_seen_from_above():
    # (an AABB's width and depth may differ in the last bit: still a disc)
    with Simulation("arena", "kinematic") as sim:
        field, cid = sim._backend._field, sim._cid
        kinds = {b: pb.getCollisionShapeData(b, -1, physicsClientId=cid)[0][2] for b in field.ids}
        round_ = [b for b, k in kinds.items() if k in (pb.GEOM_SPHERE, pb.GEOM_CYLINDER)]
        assert len(round_) == 7
        for b in round_:
            disc, cx, cy, r, _ = field._footprints[b]
            (x, y, _), _ = pb.getBasePositionAndOrientation(b, physicsClientId=cid)
            assert disc and (cx, cy) == pytest.approx((x, y), abs=1e-12)
            assert r == pytest.approx(0.035, abs=0.0051)


def _place_at_random(body: int, cid: int, rng) -> tuple[float, float]:
    """Put PyBullet body ``body`` at a random pose in and around the arena; its (x, y)."""
    x, y = rng.uniform(-0.52, 0.52, 2)
    pb.resetBasePositionAndOrientation(body, (x, y, 0.0), kin.quat(rng.uniform(-math.pi, math.pi)),
                                       physicsClientId=cid)
    return x, y


def test_skipped_closest_point_queries_would_find_nothing():
    with Simulation("arena", "kinematic") as sim:
        field, cid = sim._backend._field, sim._cid
        me = sim._learner._bid
        rng = np.random.default_rng(1)
        skipped = 0
        for _ in range(4000):
            x, y = _place_at_random(me, cid, rng)
            threshold = rng.uniform(0.001, 0.08)
            for body in field.ids:
                reach = sim._learner._radius + threshold + kin.CLOSEST_SAFETY
                if field.farther(body, x, y, reach):
                    skipped += 1
                    assert pb.getClosestPoints(me, body, threshold, physicsClientId=cid) == ()
    assert skipped > 1000


def test_colliders_out_of_a_moves_reach_are_farther_than_it():
    # _closest(..., travel) skips a collider beyond travel + CONTACT_GAP (+ safety) by its
    # outline: PyBullet must find it farther than travel + CONTACT_GAP
    with Simulation("arena", "kinematic") as sim:
        field, cid = sim._backend._field, sim._cid
        learner, mover = sim._learner, sim.movers[0].body
        me, r = learner._bid, learner._radius
        rng = np.random.default_rng(2)
        skipped = 0
        for _ in range(3000):
            x, y = _place_at_random(me, cid, rng)
            travel = rng.uniform(0.0, 0.05)
            far = travel + kin.CONTACT_GAP + kin.CLOSEST_SAFETY
            a = rng.uniform(-math.pi, math.pi)
            c = 2 * r + rng.uniform(0.0, 0.06)
            ox, oy = x + c * math.cos(a), y + c * math.sin(a)
            pb.resetBasePositionAndOrientation(mover.body, (ox, oy, 0.0), kin.quat(a),
                                               physicsClientId=cid)
            out = [b for b in field.ids if field.farther(b, x, y, r + far)]
            if c - mover._radius >= r + far:
                out.append(mover.body)
            for body in out:
                skipped += 1
                pts = pb.getClosestPoints(me, body, 0.3, physicsClientId=cid)
                assert min((q[8] for q in pts), default=math.inf) > travel + kin.CONTACT_GAP
    assert skipped > 1000

def _record_casts(monkeypatch) -> list:
    """Make every ray cast of the kinematic backend also cast all its rays, every shell in
    place; returns the list of (the cast's fractions or None, the full cast's) it fills."""
    original = kin.KinematicBackend.cast_rays
    pairs = []

    def checked(self, owners, make_rays):
        got = original(self, owners, make_rays)
        for b in self.bodies:
            b._sync()
        frm, to = make_rays()
        res = pb.rayTestBatch(frm, to, numThreads=1, collisionFilterMask=RAY_GROUP,
                              physicsClientId=self._cid)
        pairs.append((got, [r[2] for r in res]))
        return got

    monkeypatch.setattr(kin.KinematicBackend, "cast_rays", checked)
    return pairs


@pytest.mark.parametrize("rays", [1, 5])
def test_culled_rays_match_a_full_cast(monkeypatch, rays):
    from khepera.params import RobotParams

    pairs = _record_casts(monkeypatch)
    with Simulation("arena", "kinematic", params=RobotParams(ir_rays=rays), seed=4) as sim:
        _babble(sim, 250, 4)
    for got, want in pairs:
        assert (want == [1.0] * len(want)) if got is None else list(got) == want
    culled = sum(got is None for got, _ in pairs)
    assert culled > 50 and len(pairs) - culled > 50


@pytest.mark.parametrize("rays", [1, 5])
def test_culling_by_tabulated_headings_keeps_every_disc_that_meets_a_static_body(rays):
    # ray culling looks a sensor disc up at the nearest of HEADINGS headings, with its radius
    # grown to cover the rest: it keeps every sensor whose disc and reach (which hold all its
    # rays) both meet the outline of one static body
    from khepera.params import RobotParams

    with Simulation("arena", "kinematic", params=RobotParams(ir_rays=rays), seed=0) as sim:
        body, be = sim._learner, sim._backend
        field = body._field
        _, _, q, _, discs, turned = be._ray_bounds(body, sim._learner_ir.layout)
        rng = np.random.default_rng(rays)
        near = 0
        for _ in range(20000):
            x, y = rng.uniform(-0.47, 0.47, 2)
            th = rng.uniform(-50.0, 50.0)  # (headings are not wrapped)
            body._pose = (x, y, th)
            kept = body._sensors_in_reach(q, discs, turned)
            c, s = math.cos(th), math.sin(th)
            for i, (cx, cy, r) in enumerate(discs):
                wx, wy = x + c * cx - s * cy, y + s * cx + c * cy
                meets = any(not field.farther(b, wx, wy, r) and not field.farther(b, x, y, q)
                            for b in field.ids)
                near += meets
                assert i in kept or not meets
        assert near > 1000


def test_lazy_bodies_are_in_place_when_asked():
    with Simulation("arena", "kinematic", seed=5) as sim:
        _babble(sim, 40, 5)
        cid = sim._cid
        for body in [sim._learner] + [m.body for m in sim.movers]:
            x, y, th = body.pose
            pos, orn = pb.getBasePositionAndOrientation(body.body, physicsClientId=cid)
            assert pos[:2] == pytest.approx((x, y), abs=1e-12)
            yaw = pb.getEulerFromQuaternion(orn)[2]
            assert math.remainder(yaw - th, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
        sim._backend.sync_scene()
        for body in [sim._learner] + [m.body for m in sim.movers]:
            pos, _ = pb.getBasePositionAndOrientation(body.shell, physicsClientId=cid)
            assert pos[:2] == pytest.approx(body.pose[:2], abs=1e-12)


def test_culling_at_a_far_heading_matches_a_full_cast(monkeypatch):
    # a robot 2-4 cm in front of the arena's east wall at heading 1e17 rad (finite: place()
    # takes it): the culled cast must equal a full one (the tabulated headings lose the angle
    # there: th * HEADINGS / 2 pi is rounded)
    pairs = _record_casts(monkeypatch)
    with Simulation("arena", "kinematic", seed=0) as sim:
        boxes = sim._learner._field.boxes
        east = max(b[3] for b in boxes)
        wall_x = min(b[0] for b in boxes if b[3] == east)
        rng = np.random.default_rng(0)
        for _ in range(20):
            sim.robot.place(wall_x - 0.06 + rng.uniform(0, 0.02), rng.uniform(-0.2, 0.2),
                            1e17 + rng.uniform(-3.0, 3.0))
            sim.robot.read_proximity()
    assert all((list(got) if got is not None else [1.0] * len(want)) == want
               for got, want in pairs)
