"""Suction: seal rules, hold, release, and the failure modes (edge grasp, overload)."""
import numpy as np
import pytest

from agents.boxes import load_box_set
from twin.outcome import Outcome
from twin.suction import VacuumSpec
from twin.task import PackingTwin

N_SKU = len(load_box_set("env2r").skus)


@pytest.fixture(scope="module")
def twin_all_skus():
    return PackingTwin(seed=3, max_boxes=N_SKU, sequence=list(range(N_SKU)))


def test_vacuum_limits_from_cup_and_vacuum():
    s = VacuumSpec()
    assert s.hold_force == pytest.approx(np.pi * 0.025**2 * 60e3 * 0.6)
    heaviest = max(k.mass_g for k in load_box_set("env2r").skus) / 1000 * 9.81
    assert s.hold_force > 5 * heaviest  # every SKU hangs with margin at rest


def test_pick_hold_release_every_sku(twin_all_skus):
    tw = twin_all_skus
    for i in range(N_SKU):
        slot = tw.present_next()
        z0 = tw.box_pose(slot)[0][2]
        assert tw.pick() is None, tw.sku(slot).sku
        assert tw.suction.held == slot
        p_box, _ = tw.box_pose(slot)
        rel0 = p_box - tw.d.site_xpos[tw.h.tcp]
        tw.exec.hold(0.3)
        rel1 = tw.box_pose(slot)[0] - tw.d.site_xpos[tw.h.tcp]
        assert tw.box_pose(slot)[0][2] > z0 + 0.02          # lifted off the station
        assert np.linalg.norm(rel1 - rel0) < 5e-4           # held rigidly (< 0.5 mm creep)
        tw.suction.release(tw.d)
        assert tw.suction.held is None
        tw.exec.hold(0.3)
        assert tw.box_pose(slot)[0][2] < p_box[2] - 0.005  # falls once vented
        tw.task.park(tw.m, tw.d, slot)
        tw.current = None


def test_cup_on_an_edge_does_not_seal_and_the_box_stays():
    tw = PackingTwin(seed=4, max_boxes=2, sequence=[2, 2])
    slot = tw.present_next()
    half = tw.m.geom_size[tw.h.box_geom[slot]]
    res = tw.pick(grasp_offset=(half[0] - 0.01, 0.0))   # cup centre 10 mm from the edge: lip overhangs
    assert res is not None and res.outcome is Outcome.NO_SEAL
    assert "edge" in res.detail and tw.suction.held is None
    # a centred grasp on the next box of the same SKU seals
    tw.present_next()
    assert tw.pick() is None and tw.suction.held == 1


def test_overload_drops_the_box():
    weak = VacuumSpec(vacuum=2e3)  # 2 kPa: ~2.4 N hold, less than a 0.5 kg box's weight
    tw = PackingTwin(seed=5, max_boxes=1, sequence=[4], vacuum=weak)
    tw.present_next()
    res = tw.pick()
    assert res is not None and res.outcome is Outcome.DROPPED
    assert tw.suction.held is None


def test_off_centre_grasp_still_seals_and_places_accurately():
    tw = PackingTwin(seed=6, max_boxes=1, sequence=[4])
    tw.present_next()
    assert tw.pick(grasp_offset=(0.03, -0.02)) is None
    r = tw.place((0, 0, 0))
    assert r.outcome is Outcome.PLACED, r
    assert r.pos_err_mm < 3.0


def test_violent_transfer_drops_a_box_a_gentle_one_holds():
    from twin.motion import MotionSpec
    weak = VacuumSpec(vacuum=20e3)  # 24 N hold: 5x the 0.5 kg box's weight, but little margin for inertia
    out = {}
    for speed in (0.8, 1.5):
        tw = PackingTwin(seed=5, max_boxes=1, sequence=[4], vacuum=weak, motion=MotionSpec(tool_speed=speed))
        tw.present_next()
        assert tw.pick() is None
        out[speed] = tw.place((0, 0, 0)).outcome
    assert out[0.8] is Outcome.PLACED
    assert out[1.5] is Outcome.DROPPED
