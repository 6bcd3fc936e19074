"""``/api/v1/tokens``: create, list and revoke scoped API tokens (the ``admin`` scope in token mode).

The same operations as ``hilstab token create|list|revoke``, on the same table. With
``HILSTAB_AUTH_MODE=token`` the guard (:mod:`app.api.auth`) lets only an ``admin`` token
(or ``HILSTAB_API_TOKEN``) reach these routes: 401 without a valid token, 403 with a
``read`` or ``write`` one.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response, status

from app.api.body import BodyRoute
from app.api.deps import SessionDep
from app.api.params import PageDep, path_id
from app.domains.tokens import service
from app.domains.tokens.schemas import TokenCreate, TokenCreated, TokenList, TokenRead
from app.domains.tokens.service import TokenInfo

router = APIRouter(prefix="/tokens", tags=["tokens"], route_class=BodyRoute)

TokenId = Annotated[int, path_id("Token id.")]


def _read(info: TokenInfo) -> TokenRead:
    return TokenRead(id=info.id, name=info.name, scope=info.scope, session_id=info.session_id,
                     created_at=info.created_at, last_used_at=info.last_used_at, revoked_at=info.revoked_at)


@router.post("", status_code=status.HTTP_201_CREATED, response_model=TokenCreated)
def create_token(body: TokenCreate, session: SessionDep, response: Response) -> TokenCreated:
    """Make a token: 32 random bytes, returned once in ``token``; only its SHA-256 is stored."""
    info, token = service.create(session, body.name, body.scope)
    response.headers["Cache-Control"] = "no-store"
    response.headers["Location"] = f"/api/v1/tokens/{info.id}"
    return TokenCreated(**_read(info).model_dump(), token=token)


@router.get("", response_model=TokenList)
def list_tokens(
    session: SessionDep, page: PageDep,
    share_links: Annotated[bool | None, Query(description="true: only session share links; false: only API "
                                                          "tokens; omitted: both.")] = None,
) -> TokenList:
    """The tokens and share links (revoked ones too), oldest first: names, scopes, times; never a token."""
    infos, total = service.list_page(session, limit=page.limit, offset=page.offset, shares=share_links)
    return TokenList(items=[_read(i) for i in infos], total=total, limit=page.limit, offset=page.offset)


@router.get("/{token_id}", response_model=TokenRead)
def get_token(token_id: TokenId, session: SessionDep) -> TokenRead:
    """One token's record (never the token)."""
    return _read(service.get(session, token_id))


@router.delete("/{token_id}", response_model=TokenRead)
def revoke_token(token_id: TokenId, session: SessionDep) -> TokenRead:
    """Revoke a token (or a share link): refused from the next request on; the record stays. Idempotent."""
    return _read(service.revoke_id(session, token_id))
