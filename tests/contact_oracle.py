"""The test oracle for robot contacts: foot-bots in pymunk (Chipmunk2D) with the bodies and joints that
ARGoS 3's dynamics2d gives them (docs/reference-mechanics.md, "Contacts between robots").

Every robot is a dynamic base disc (1.6 kg, radius 0.085036758 m, no bounce, friction 0.7 per shape) and a
gripper body of 1.6 / 20 kg pinned to it (a 1 cm sensor disc at the front edge that never collides); an
infinite-mass control body carries the wheels' velocity, and the base follows it through a pivot joint
(15 N at most, no position correction) and a gear joint (150 N m at most).  Once per tick (16 per second)
the control body takes the commanded velocity, along the base's heading of that moment; then 10 physics
steps of 10 iterations.  Nothing here is the engine's code: it is Chipmunk's solver, set up the way
dynamics2d sets up its own copy of Chipmunk.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk

RADIUS = 0.085036758
BASE_MASS = 1.6
GRIPPER_MASS = BASE_MASS / 20.0
SHAPE_FRICTION = 0.7
MAX_FORCE = 15.0
MAX_TORQUE = 150.0
TICKS_PER_SECOND = 16
STEPS_PER_TICK = 10


class _FootBot:
    def __init__(self, space: pymunk.Space, x: float, y: float, heading: float, speed: float, turn: float):
        # dynamics2d's moment: cpMomentForCircle with the diameter where the outer radius goes
        moment = pymunk.moment_for_circle(BASE_MASS, 0.0, 2.0 * RADIUS)
        self.base = pymunk.Body(BASE_MASS, moment)
        self.base.position = (x, y)
        self.base.angle = heading
        body = pymunk.Circle(self.base, RADIUS)
        body.elasticity = 0.0
        body.friction = SHAPE_FRICTION
        self.control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        linear = pymunk.PivotJoint(self.base, self.control, (0.0, 0.0), (0.0, 0.0))
        linear.max_bias = 0.0
        linear.max_force = MAX_FORCE
        angular = pymunk.GearJoint(self.base, self.control, 0.0, 1.0)
        angular.max_bias = 0.0
        angular.max_force = MAX_TORQUE
        gripper = pymunk.Body(GRIPPER_MASS, moment)
        gripper.position = (x, y)
        gripper.angle = heading
        bump = pymunk.Circle(gripper, 0.01, (RADIUS, 0.0))
        bump.sensor = True
        pin = pymunk.PivotJoint(self.base, gripper, (0.0, 0.0), (0.0, 0.0))
        hold = pymunk.GearJoint(self.base, gripper, 0.0, 1.0)
        hold.max_bias = 0.0
        hold.max_force = MAX_TORQUE
        space.add(self.base, body, self.control, linear, angular, gripper, bump, pin, hold)
        self.speed = speed
        self.turn = turn

    def command(self) -> None:
        # the differential steering sets the control body's velocity once per tick, along the heading
        heading = self.base.angle
        self.control.velocity = (self.speed * math.cos(heading), self.speed * math.sin(heading))
        self.control.angular_velocity = self.turn


def drive(poses: np.ndarray, commands: np.ndarray, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """As llmforage.engine.wheels.drive at 16 ticks per second: poses (n, 3), commands (n, 2: speed m/s,
    turn rate rad/s); the poses after every tick (ticks + 1, n, 3) and the speeds at the end."""
    space = pymunk.Space()
    space.iterations = STEPS_PER_TICK
    bots = [_FootBot(space, *pose, *cmd) for pose, cmd in zip(poses, commands, strict=True)]
    ticks = int(round(duration * TICKS_PER_SECOND))
    out = np.zeros((ticks + 1, len(bots), 3))
    for t in range(ticks + 1):
        if t > 0:
            for bot in bots:
                bot.command()
            for _ in range(STEPS_PER_TICK):
                space.step(1.0 / TICKS_PER_SECOND / STEPS_PER_TICK)
        for r, bot in enumerate(bots):
            out[t, r] = (bot.base.position.x, bot.base.position.y, bot.base.angle)
    speeds = np.array([bot.base.velocity.length for bot in bots])
    return out, speeds
