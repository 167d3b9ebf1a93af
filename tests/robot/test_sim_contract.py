"""The simulated driver passes the shared driver contract."""

import pytest

from server.robot import kinematics

from .contract import DriverContract, Rig


class TestSimDriver(DriverContract):
    @pytest.fixture
    def rig(self, sim):
        def pose():
            return kinematics.degrees_to_pulses(sim.world.joint_degrees(), sim.settings.servo)

        return Rig(sim.arm, sim.camera, sim.clock, pose)
