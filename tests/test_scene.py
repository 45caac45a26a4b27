"""Scenes (ard_pp/scene.py): what a shape and a scene refuse, and the built-in worlds' scenes: their
sizes, the highway's moving cars, and positions that follow the planned states."""

import math

import numpy as np
import pytest

from ard_pp.env import has_scene, make_world
from ard_pp.env import highway as road
from ard_pp.env.lavaland import LAVA, TERRAINS
from ard_pp.errors import InvalidInputError
from ard_pp.plan import plan_trajectories
from ard_pp.scene import Scene, Shape, shape_at

SQUARE = (0.0, 0.0, 1.0, 1.0)


def refused(build, field):
    with pytest.raises(InvalidInputError) as raised:
        build()
    assert raised.value.field == field, str(raised.value)
    return str(raised.value)


@pytest.mark.parametrize("colour", ["#abc", "#A0b1C2", "darkorange", "red", ""])
def test_colours_of_the_three_forms_are_taken(colour):
    assert Shape("rect", SQUARE, fill=colour, stroke=colour).fill == colour


@pytest.mark.parametrize(
    "colour",
    ["#abcd", "#ggg", "Red", "re", "url(#x)", "red;x", "</text><script>", "rgb(0,0,0)", "a" * 21, " red"],
)
def test_anything_else_as_a_colour_is_refused(colour):
    assert "CSS colour name" in refused(lambda: Shape("rect", SQUARE, fill=colour), "fill")
    refused(lambda: Shape("rect", SQUARE, stroke=colour), "stroke")


@pytest.mark.parametrize(
    "kind, points, fields, field",
    [
        ("rect", (0, 0, 1), {}, "points"),
        ("rect", (0, 0, -1, 1), {}, "points"),
        ("polygon", (0, 0, 1, 1), {}, "points"),
        ("polygon", (0, 0, 1, 1, 2), {}, "points"),
        ("polyline", (0, 0), {}, "points"),
        ("circle", (0, 0), {}, "size"),
        ("circle", (0, 0, 1), {"size": 1.0}, "points"),
        ("text", (0, 0), {}, "text"),
        ("text", (0, 0), {"text": "x" * 201}, "text"),
        ("rect", SQUARE, {"label": "x" * 65}, "label"),
        ("rect", (0, math.nan, 1, 1), {}, "points[1]"),
        ("rect", SQUARE, {"stroke_width": math.inf}, "stroke_width"),
        ("rect", SQUARE, {"opacity": 1.5}, "opacity"),
        ("rect", SQUARE, {"size": -1.0}, "size"),
        ("rect", SQUARE, {"track": (0.0, 1.0, 2.0)}, "track"),
        ("rect", SQUARE, {"dash": (1.0, -1.0)}, "dash"),
        ("star", SQUARE, {}, "kind"),
    ],
)
def test_malformed_shapes_are_refused_at_their_field(kind, points, fields, field):
    refused(lambda: Shape(kind, points, **fields), field)


def test_the_limits_themselves_are_taken():
    assert Shape("text", (0, 0), text="x" * 200, label="y" * 64).text == "x" * 200
    assert Shape("polygon", (0, 0, 1, 0, 0, 1)).points == (0.0, 0.0, 1.0, 0.0, 0.0, 1.0)
    assert Shape("polyline", (0, 0, 1, 1), dash=(0.1, 0.2)).dash == (0.1, 0.2)
    assert Shape("circle", (1, 2), size=0.5, opacity=1.0).opacity == 1.0


def test_a_scene_checks_its_view_horizon_and_tracks():
    moving = Shape("rect", SQUARE, track=(0.0,) * 6)  # H = 2: 3 offsets
    assert Scene(SQUARE, (moving,), horizon=2).shapes == (moving,)
    assert "(horizon + 1) * 2 = 8" in refused(
        lambda: Scene(SQUARE, (Shape("rect", SQUARE), moving), horizon=3), "shapes[1].track"
    )
    refused(lambda: Scene((0, 0, 0, 1)), "view")
    refused(lambda: Scene((0, 0, 1)), "view")
    refused(lambda: Scene(SQUARE, horizon=0), "horizon")
    refused(lambda: Scene(SQUARE, horizon=2.5), "horizon")
    refused(lambda: Scene(SQUARE, time_step=-1.0), "time_step")
    refused(lambda: Scene(SQUARE, agent_size=math.nan), "agent_size")
    assert refused(lambda: shape_at("shapes[4]", kind="rect", points=SQUARE, fill="bad!"), "shapes[4].fill")


def test_the_lavaland_scene_has_a_square_per_cell_and_the_start():
    world = make_world("lavaland")
    assert has_scene(world)
    task = world.deploy_tasks()[3]
    scene = world.scene(task)
    assert scene.view == (0.0, 0.0, 10.0, 10.0) and scene.horizon == world.horizon
    cells, (start,) = scene.shapes[:100], scene.shapes[100:]
    assert [c.label for c in cells] == [TERRAINS[int(code)] for code in task[:100]]
    assert cells[23].points == (3.0, 2.0, 1.0, 1.0)  # row 2, column 3: x = column, y = row
    assert any(c.label == "lava" for c in cells) == (LAVA in task[:100])
    assert start.kind == "circle" and start.points == (task[101] + 0.5, task[100] + 0.5)


def test_lavaland_positions_are_the_centres_of_the_visited_cells():
    world = make_world("lavaland")
    tasks = world.deploy_tasks()[:3]
    plans = plan_trajectories(np.tile([[1.0, 0.1, 0.4, 4.0]], (3, 1)).astype(np.float32), tasks, None, world)
    positions = world.scene_positions(plans.states)
    assert positions.shape == (3, world.horizon + 1, 2)
    np.testing.assert_array_equal(positions[..., 0], plans.states[..., 1] + 0.5)
    np.testing.assert_array_equal(positions[..., 1], plans.states[..., 0] + 0.5)
    np.testing.assert_array_equal(positions[:, 0], tasks[:, [101, 100]] + 0.5)  # the start first


@pytest.mark.parametrize("name", ["highway", "highway-bounded"])
def test_the_highway_scene_shows_the_road_cars_and_cones_in_the_driving_direction(name):
    world = make_world(name)
    assert has_scene(world)
    task = road.INITIAL_TASKS[1]  # car0_y, car1_y, cone0 (x, y), cone1 (x, y)
    scene = world.scene(task)
    assert (scene.horizon, scene.time_step) == (road.HORIZON, road.DT)
    x, y, width, height = scene.view
    assert (y, height) == (-0.3, 0.6)  # across the road: fences at +-0.26 inside
    by_label = {}
    for shape in scene.shapes:
        by_label.setdefault(shape.label, []).append(shape)
    assert len(by_label["lane line"]) == 2 and all(s.dash for s in by_label["lane line"])
    assert len(by_label["fence"]) == 2 and len(by_label["road edge"]) == 2
    assert by_label["goal lane"][0].points[1] == road.LANE_CENTRES[road.GOAL_LANE]  # at the top: y = x
    for label, lane_x, start_y in (("car 0 (ego lane)", 0.0, task[0]), ("car 1 (goal lane)", -0.13, task[1])):
        (car,) = by_label[label]
        assert car.kind == "polygon" and len(car.track) == 2 * (road.HORIZON + 1)
        assert np.mean(car.points[0::2]) == pytest.approx(start_y) and np.mean(car.points[1::2]) == pytest.approx(
            lane_x
        )
        offsets = np.array(car.track).reshape(-1, 2)
        np.testing.assert_allclose(offsets[:, 0], road.OTHER_CAR_SPEED * road.DT * np.arange(road.HORIZON + 1))
        assert not offsets[:, 1].any()
        end_x = np.mean(car.points[0::2]) + offsets[-1, 0]
        assert x <= end_x <= x + width  # where it ends is in view
    for cone, (cone_x, cone_y) in zip(("cone 0", "cone 1"), task[2:].reshape(2, 2)):
        (shape,) = by_label[cone]
        assert np.mean(shape.points[1::2]) == pytest.approx(cone_x) and x < cone_y < x + width
    (ego,) = by_label["ego start"]
    assert not ego.fill and ego.stroke == "black"


def test_highway_positions_follow_the_planned_states(fast_planner):
    world = make_world("highway")
    tasks = road.INITIAL_TASKS
    plans = plan_trajectories(np.tile(road.TRUE_WEIGHTS, (2, 1)), tasks, fast_planner, world)
    positions = world.scene_positions(plans.states)
    assert positions.shape == (2, road.HORIZON + 1, 2)
    np.testing.assert_array_equal(positions[..., 0], plans.states[..., 1])  # driving direction
    np.testing.assert_array_equal(positions[..., 1], plans.states[..., 0])  # downwards: the driver's right
    assert positions[0, 0].tolist() == [road.EGO_START[1], road.EGO_START[0]]
    with pytest.raises(InvalidInputError):
        world.scene_positions(plans.states[..., :2])
    with pytest.raises(InvalidInputError):
        world.scene(tasks[0][:5])
