"""What every experimenter route shares: the runtime of a request, the token check, 404s
(the app registers :func:`not_found` for ``NotFound``, so routes just query the store)."""

from __future__ import annotations

from fastapi import Depends, HTTPException, Request
from fastapi.responses import JSONResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from records.rows import NotFound

from ..runtime import Runtime
from ..http.openapi import answers
from ..throttle import retry_header

bearer = HTTPBearer(auto_error=False, description="the experimenter token printed by `hsc serve`")


def runtime(request: Request) -> Runtime:
    return request.app.state.runtime


@answers(401, 429)
def require_admin(request: Request, cred: HTTPAuthorizationCredentials | None = Depends(bearer)) -> Runtime:
    """The experimenter token, checked first: the right one always gets in, however many wrong
    ones came from its address (behind one proxy, everyone's); wrong ones are counted per
    address (``Runtime.auth``, across workers on a shared store) and past the budget get 429."""
    rt = runtime(request)
    if cred is None or cred.scheme.lower() != "bearer":
        raise HTTPException(401, "missing experimenter token: send 'Authorization: Bearer <token>'",
                            headers={"WWW-Authenticate": "Bearer"})
    if rt.check_admin(cred.credentials):
        return rt
    address = request.client.host if request.client else "?"
    wait = rt.auth.failed(address)
    if wait > 0:
        raise HTTPException(429, f"too many wrong experimenter tokens from {address}: wrong ones are refused for "
                            f"{retry_header(wait)} s (the right token works meanwhile)",
                            headers={"Retry-After": retry_header(wait)})
    raise HTTPException(401, "wrong experimenter token (participant tokens do not open experimenter routes)",
                        headers={"WWW-Authenticate": "Bearer"})


async def not_found(request: Request, exc: NotFound) -> JSONResponse:
    """A stored row that does not exist (``records.rows.NotFound``, raised by any store query a
    route makes) answers 404 with the store's message, like an ``HTTPException(404)``."""
    return JSONResponse({"detail": str(exc)}, status_code=404)
