"""`GroupProcessor`: one tracker pass for the robots in a rendered frame, each robot's
controller, the safety layer between them and the links, each change of input handed back
to its controller (`override`) and sent."""

from __future__ import annotations

from gpibot.control.barrier import SafetyLayer
from gpibot.control.trajectory import Line
from gpibot.control.unicycle import UnicycleController
from gpibot.loop.config import RunConfig
from gpibot.loop.group_step import GroupProcessor
from gpibot.loop.simulated_bench import SimBench, scene_url, sim_tracker
from gpibot.loop.step import FrameProcessor
from gpibot.vision.camera import SimSource
from gpibot.vision.group import GroupMeasurer

POSES = [(0, (0.6, 0.75, 0.0)), (1, (0.9, 0.75, 3.14159))]


def _group(clock_t: list[float], sent: list[tuple[int, int, int, int]]
           ) -> tuple[GroupProcessor, SimSource]:
    """Two robots 0.3 m apart facing each other, the camera filming them."""
    cfg = RunConfig()
    source = SimSource.from_url(scene_url(cfg), poses=lambda t: POSES)
    floor = SimBench.floor(source, "exact")
    tracker = sim_tracker(cfg, source.camera.config.marker, source.size[0])
    # Each reference runs through the other robot: the controllers drive them together.
    refs = [Line((0.6, 0.75), (1.0, 0.75), 0.0, 20.0), Line((0.9, 0.75), (0.5, 0.75), 0.0, 20.0)]
    robots = [FrameProcessor(None, UnicycleController(cfg.controller, r),
                             lambda left, right, f, k=k: sent.append((k, left, right, f)),
                             lambda: clock_t[0], quantum=cfg.time_quantum_s,
                             camera_latency_s=0.03, max_age_s=0.25)
              for k, r in enumerate(refs)]
    c = cfg.controller
    layer = SafetyLayer(cfg.group.safety, cfg.arena_m, c.wheel_radius_m, c.wheelbase_m,
                        c.wheel_limit())
    group = GroupProcessor(GroupMeasurer(floor, tracker, [0, 1]), robots, layer,
                           lambda: clock_t[0])
    return group, source


def test_the_safety_layer_changes_the_inputs_and_the_controllers_are_told() -> None:
    clock_t = [0.0]
    sent: list[tuple[int, int, int, int]] = []
    group, source = _group(clock_t, sent)
    group.go(0.0)
    steps = []
    for k in range(40):
        frame = source.shoot(3.0 + k / 30)
        clock_t[0] = frame.t + 0.01
        steps.append(group.process(frame, clock_t[0], [True, True]))
    assert all(m.found for g in steps for m in g.measurements)
    assert [m.marker_id for m in steps[0].measurements] == [0, 1]
    acted = [g for g in steps if g.safety is not None and g.safety.intervened.any()]
    assert acted, "robots driven into each other: the safety layer must act"
    g = acted[-1]
    for k, step in enumerate(g.steps):
        assert step is not None
        if g.intervened(k):
            # What the robot is sent is the layer's input, not its controller's.
            assert (step.command.u1, step.command.u2) == tuple(g.safety.inputs[k])
            assert tuple(g.wanted[k]) != (step.command.u1, step.command.u2)
        assert (k, *step.command.pulses, g.frame.index) in sent
    assert len(sent) == 2 * len(steps)


def test_a_stopped_robot_is_not_stepped_or_sent() -> None:
    clock_t = [0.0]
    sent: list[tuple[int, int, int, int]] = []
    group, source = _group(clock_t, sent)
    group.go(0.0)
    for k in range(3):
        frame = source.shoot(3.0 + k / 30)
        clock_t[0] = frame.t + 0.01
        g = group.process(frame, clock_t[0], [True, k == 0])
    assert g.steps[1] is None and g.steps[0] is not None
    assert g.wanted[1].tolist() == [0.0, 0.0]
    assert [s[0] for s in sent] == [0, 1, 0, 0]
