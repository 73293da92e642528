"""``GET /api/v1/cameras/{id}/adaptation``: where the camera's background site adaptation stands."""

from __future__ import annotations

from fastapi import APIRouter
from pydantic import BaseModel, ConfigDict, Field

from service.api.deps import Camera
from service.api.errors import ApiError
from service.api.schemas import error_responses
from service.types import SCHEMA_VERSION

router = APIRouter(prefix="/api/v1/cameras", tags=["cameras"])


class AgreementDoc(BaseModel):
    """Weights against the teacher's labels of the held-back frames."""

    model_config = ConfigDict(extra="allow")

    ap50: float = Field(description="AP at IoU 0.5 against the teacher's boxes.")
    ap: float = Field(description="AP over IoU 0.50:0.95.")
    count_mae: float = Field(description="Mean absolute count error a frame, against the teacher's count.")
    count_bias: float = Field(description="Mean signed count error a frame (positive: counts too many).")
    conf: float = Field(description="The counting threshold these figures were taken at.")


class AdaptationDoc(BaseModel):
    """A camera's site adaptation (``cameras[].adaptation``), as ``service.types.AdaptationStatus``."""

    model_config = ConfigDict(extra="forbid")

    v: int = SCHEMA_VERSION
    camera: str
    state: str = Field(description="collecting, adapting, adapted, rejected or failed.")
    frames: int = Field(description="Distinct frames collected.")
    frames_needed: int = Field(description="Frames collected before an adaptation starts.")
    updated_at: str = Field(description="ISO 8601 UTC time of the last change.")
    started_at: str | None = Field(description="When the last adaptation process started.")
    finished_at: str | None = Field(description="When it finished.")
    before: AgreementDoc | None = Field(description="The starting weights' agreement with the teacher.")
    after: AgreementDoc | None = Field(description="The adapted weights' agreement with the teacher.")
    weights: str | None = Field(description="The adapted weights file the camera runs (state adapted).")
    error: str | None = Field(description="Why the last adaptation failed (state failed).")
    runs: int = Field(description="Adaptation processes finished for this camera.")
    retries: int = Field(0, description="Failed tries in a row (0 after one that did not fail).")
    next_try_at: str | None = Field(
        None,
        description="ISO 8601 UTC time a failed adaptation is tried again (null: not failed, or no more tries).",
    )


@router.get(
    "/{camera_id}/adaptation",
    operation_id="get_adaptation",
    response_model=AdaptationDoc,
    responses=error_responses(401, 404, 422),
)
async def get_adaptation(cam: Camera) -> AdaptationDoc:
    """The camera's background site adaptation: state, frames collected, and the agreement with the
    teacher before and after. 404 ``adaptation_off`` when the camera's ``adaptation.enabled`` is off."""
    status = cam.adaptation
    if status is None:
        raise ApiError(
            404, "adaptation_off", f"camera {cam.info.id!r} has no site adaptation (adaptation.enabled)"
        )
    return AdaptationDoc.model_validate({**status.to_json(), "camera": cam.info.id})
