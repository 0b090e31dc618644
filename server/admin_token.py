"""The experimenter's token: stored as its SHA-256 in the store's config, checked in constant time.

The first start stores the hash of the configured token (``HSC_ADMIN_TOKEN``) or of a generated
one; later starts only check that a configured token is the stored one. Replacing it is
``hsc token --reset``'s job, never a start's.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets

from .settings import ADMIN_TOKEN_ENV

#: The config key of the token's hash.
ADMIN_HASH_KEY = "admin_token_sha256"


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def new_token() -> str:
    return secrets.token_urlsafe(18)


class TokenMismatch(ValueError):
    """The configured experimenter token is not the one stored in the data folder."""


class AdminToken:
    """Mixed into :class:`server.runtime.Runtime` (its ``store`` and ``settings``)."""

    def _init_admin_token(self) -> str | None:
        """The stored token's hash, set on the first start (see the module's docstring).

        Returns the token in clear only when it was just generated (to print once).
        """
        stored = self.store.get_config(ADMIN_HASH_KEY)
        given = self.settings.admin_token
        if stored is None:
            token = given or new_token()
            self.store.set_config(ADMIN_HASH_KEY, hash_token(token))
            return None if given else token
        if given and not hmac.compare_digest(hash_token(given), stored):
            folder, target = self.settings.data_dir, self.settings.store_target
            where, flag = (str(folder), f"--data {folder}") if not target.shared else (str(target), "--database URL")
            raise TokenMismatch(f"{ADMIN_TOKEN_ENV} is not the experimenter token stored in {where!r}; unset "
                                f"it to keep the stored token, or replace the stored one with `hsc token --reset "
                                f"{flag}` (while no server runs on that store)")
        return None

    def check_admin(self, token: str | None) -> bool:
        expected = self.store.get_config(ADMIN_HASH_KEY)
        return bool(token and expected) and hmac.compare_digest(hash_token(token), expected)
