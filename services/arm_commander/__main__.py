"""`python -m services.arm_commander`: the arm commander against the configured broker."""

from __future__ import annotations

import sys

from pydantic import ValidationError

from services.arm_commander.config import ArmConfig
from services.arm_commander.guarding import load_guard
from services.arm_commander.service import body_for
from services.arm_commander.settings import ArmSettings
from shared.armmodel.scene import SceneError
from shared.runner import run_service


def main() -> int:
    try:
        settings = ArmSettings()
        ArmConfig.load(settings.config_file)  # a bad per-arm file stops here, not mid-run
        load_guard(settings.scene_file)  # and so does a bad greenhouse layout
    except (ValidationError, OSError, SceneError) as exc:
        print(f"arm_commander: invalid configuration: {exc}", file=sys.stderr)
        return 2
    return run_service("arm_commander", settings, body_for(settings))


if __name__ == "__main__":
    sys.exit(main())
