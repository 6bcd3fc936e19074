"""``/api/v1/approvals`` and a model's approval history and badge."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header, Query, Response, status

from app.api.body import BodyRoute
from app.api.deps import SessionDep, SettingsDep
from app.api.params import ModelId, PageDep, path_id
from app.domains.approvals import service
from app.domains.approvals.schemas import ApprovalCreate, ApprovalList, ApprovalRead

router = APIRouter(tags=["approvals"], route_class=BodyRoute)

ApprovalId = Annotated[int, path_id("Approval id.")]
PolicyName = Annotated[str | None, Query(max_length=200, description="Only approvals by this policy name.")]

#: Badges are cheap to recompute but are fetched by every page view of a README.
BADGE_CACHE_CONTROL = "public, max-age=300"


@router.post("/approvals", status_code=status.HTTP_201_CREATED, response_model=ApprovalRead)
def create_approval(body: ApprovalCreate, session: SessionDep, settings: SettingsDep, response: Response) -> ApprovalRead:
    """Run an approval policy on stored objects (model, measurement, controller, baseline) and store the verdict."""
    out = service.create(session, body, settings)
    response.headers["Location"] = f"/api/v1/approvals/{out.id}"
    return out


@router.get("/approvals/{approval_id}", response_model=ApprovalRead)
def get_approval(approval_id: ApprovalId, session: SessionDep) -> ApprovalRead:
    """A stored approval: verdict, every check, the policy and its hash, the engine version, the time."""
    return service.get(session, approval_id)


@router.get("/models/{model_id}/approvals", response_model=ApprovalList)
def model_approvals(
    model_id: ModelId, session: SessionDep, settings: SettingsDep, page: PageDep, policy: PolicyName = None,
) -> ApprovalList:
    """A model's approval history, newest first."""
    return service.history(session, settings, model_id, policy=policy, limit=page.limit, offset=page.offset)


@router.get("/models/{model_id}/badge.svg", response_class=Response,
            responses={200: {"content": {"image/svg+xml": {}}, "description": "The badge."}, 304: {"description": "Not modified."}})
def model_badge(
    model_id: ModelId, session: SessionDep, policy: PolicyName = None,
    if_none_match: Annotated[str | None, Header()] = None,
) -> Response:
    """An SVG badge of the model's latest approval (approved / rejected / none, with the date), cacheable."""
    svg, etag = service.badge(session, model_id, policy)
    headers = {"Cache-Control": BADGE_CACHE_CONTROL, "ETag": etag}
    if if_none_match is not None and etag in [t.strip() for t in if_none_match.split(",")]:
        return Response(status_code=status.HTTP_304_NOT_MODIFIED, headers=headers)
    return Response(content=svg, media_type="image/svg+xml", headers=headers)
