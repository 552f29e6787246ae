"""GEDS agrees with the grid where it should: every grid-legal configuration of a small task,
settled on the hinged GEDS hose (docs/geds_report.md)."""

from __future__ import annotations

import numpy as np
import pytest

from drrql.constants import NONE
from drrql.geds import agreement
from drrql.geds.env import GedsHoseWorld
from drrql.task import HoseTask


def _task(n: int, length: float, check: bool) -> HoseTask:
    start = tuple((k + 1, 0) for k in range(n))
    return HoseTask(start=start, goal=(-2, -2), half_width=4, max_segment=length,
                    check_crossing=check)  # fmt: skip


def test_grid_configurations():
    task = _task(2, 2.0, True)
    legal, exhaustive = agreement.grid_legal(task)
    assert exhaustive and len(legal) == 136  # of 13² offset tuples
    stay = [NONE, NONE]
    assert {int(task.encode(v[1:])) for v in legal} == {
        c for c in range(13**2) if task.move(task.decode(c), stay).violations == ()
    }
    over = agreement.grid_overstretched(task, 50)
    assert len(over) == 50
    for v in over:
        assert task.move(v[1:], stay).violations == ("overstretch",)
    sample, exhaustive = agreement.grid_legal(HoseTask(), 30, seed=2)
    assert not exhaustive and len(sample) == 30


@pytest.mark.parametrize("check", [False, True], ids=["crossing-off", "crossing-on"])
def test_every_grid_legal_configuration_is_geds_legal_at_rest(check):
    """N = 2, L = 2, all of the grid's configurations: none overstretched on the hinged GEDS
    hose at rest (largest piece strain far below the threshold), every grid-overstretched one
    flagged by the strain alone, and, with the crossing check, every configuration has a simple
    rest shape. Every single move the grid allows from them is legal on GEDS too, and every move
    the grid calls overstretch is flagged by the strain alone."""
    task = _task(2, 2.0, check)
    legal, _ = agreement.grid_legal(task)
    world = GedsHoseWorld(task)
    rest = agreement.settle_all(world, legal)
    assert not rest.overstretched(world.max_strain).any()
    assert rest.strain.max() < world.max_strain / 3
    if check:
        assert rest.simple.all()
    over = agreement.settle_all(world, agreement.grid_overstretched(task, 60))
    assert over.overstretched(world.max_strain).all()
    moves = agreement.move_verdicts(world, legal, len(legal))
    assert moves["grid_legal_moves"] > 300
    assert moves["geds_violations_on_grid_legal_moves"] == {}
    assert moves["grid_overstretch_moves_flagged_by_strain"] == moves["grid_overstretch_moves"]


def test_smooth_hose_strains_taut_pieces_where_the_hinged_one_does_not():
    """The cause the study separates: two taut pieces (chords = L) meeting at a right angle at
    a robot. Through a smooth (C²) attachment they must bend near the robot and stretch (about
    1 % at 64 control points); through a hinge they stay straight and unstrained."""
    task = HoseTask(start=((4, 0), (4, 4)), goal=(-2, -2), check_crossing=False)
    verts = task.start_vertices
    smooth = GedsHoseWorld(task, attachment="smooth", n_control=64)
    hinged = GedsHoseWorld(task)
    smooth.settle_at(verts)
    hinged.settle_at(verts)
    assert smooth.piece_strain().min() > 0.005
    assert np.abs(hinged.piece_strain()).max() < 1e-4


def test_attribution_names_the_resolution_of_a_coarse_smooth_hose():
    """A smooth hose of 12 control points reads spurious strain on a legal configuration with a
    tight slack loop; at 4× the spans it goes away, and the study says so."""
    task = HoseTask(start=((4, 0), (3, 0), (3, 4)), goal=(-2, -2), check_crossing=False)
    world = GedsHoseWorld(task, attachment="smooth", n_control=12, max_strain=0.005)
    configs = task.start_vertices[None]
    rest = agreement.settle_all(world, configs)
    assert rest.overstretched(world.max_strain).all()
    got = agreement.attribute(world, configs, rest)
    assert sum(got["counts"].values()) == 1
    assert got["counts"]["resolution"] + got["counts"]["taut piece"] == 1


@pytest.mark.slow
def test_three_robots_exhaustive():
    """N = 3, L = 2 (2,197 offset tuples): no overstretch disagreement at rest or on any grid-legal
    move; each remaining crossing at rest is one where no bulge pattern gives a simple shape."""
    for check in (False, True):
        task = _task(3, 2.0, check)
        legal, _ = agreement.grid_legal(task)
        world = GedsHoseWorld(task)
        rest = agreement.settle_all(world, legal)
        assert not rest.overstretched(world.max_strain).any()
        causes = agreement.attribute(world, legal, rest)["counts"]
        assert set(np.flatnonzero(list(causes.values()))) <= {agreement.CAUSES.index("crossing")}
        moves = agreement.move_verdicts(world, legal, len(legal))
        assert "overstretch" not in moves["geds_violations_on_grid_legal_moves"]
