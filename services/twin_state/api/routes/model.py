"""`/api/v1/arm/model` and `/api/v1/scene`: the arm's geometry (from its MJCF) and the
greenhouse layout the collision guard checks, for the page's 3D view (viewer and up)."""

from __future__ import annotations

from fastapi import APIRouter

from services.twin_state.api.deps import TwinDep, ViewerDep
from shared.armmodel.geometry import ArmGeometry
from shared.armmodel.scene import Scene

router = APIRouter(prefix="/api/v1", tags=["model"])


@router.get("/arm/model", response_model=ArmGeometry)
async def arm_model(svc: TwinDep, who: ViewerDep) -> ArmGeometry:
    return svc.physics.geometry


@router.get("/scene", response_model=Scene)
async def scene(svc: TwinDep, who: ViewerDep) -> Scene:
    return svc.physics.scene
