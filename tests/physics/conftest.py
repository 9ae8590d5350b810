"""The twin's and the arm commander's fixtures, for tests that run both with a scene."""

from tests.arm.conftest import start_arm
from tests.twin.conftest import start_twin, twin

__all__ = ["start_arm", "start_twin", "twin"]
