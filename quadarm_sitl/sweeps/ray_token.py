"""Ray's token authentication, as a sweep's driver meets it (docs/sweeps.md, "The
cluster's token"): why the cluster refused this driver, and the fix, in one line.

Ray (2.61) asks every process of a cluster, each node and each driver, for the cluster's
token, unless RAY_AUTH_MODE is "disabled" on all of them (it takes "token", the default
when unset, or "disabled", in any case, and refuses anything else). A process takes its token from
RAY_AUTH_TOKEN, else from the file RAY_AUTH_TOKEN_PATH names, else from ~/.ray/auth_token,
in that order: the first that is set, even when it holds no token (then Ray refuses
rather than look further).
"""

from __future__ import annotations

import os
from pathlib import Path

DOCS = "docs/sweeps.md, \"The cluster's token\""
HEAD_TOKEN = "the head's token (`ray get-auth-token` there)"
TOKEN_FILE = Path(".ray") / "auth_token"     # in HOME, where Ray keeps a token
IN_HOME = f"~/{TOKEN_FILE}"
AUTH_MODES = ("token", "disabled")           # RAY_AUTH_MODE's values, in any case


def auth_mode_problem() -> str | None:
    """What Ray would refuse in RAY_AUTH_MODE (one line naming the fix), None if nothing."""
    mode = os.environ.get("RAY_AUTH_MODE")
    if mode is None or mode.lower() in AUTH_MODES:
        return None
    return (f"RAY_AUTH_MODE={mode!r}: Ray takes 'token' (the default, when it is unset) "
            f"or 'disabled' ({DOCS})")


def _auth_disabled() -> bool:
    return os.environ.get("RAY_AUTH_MODE", "").lower() == "disabled"


def _holds_a_token(path: Path) -> bool:
    try:
        return bool(path.read_text().strip())
    except OSError:
        return False


def token_source() -> tuple[str, bool]:
    """Where Ray looks for this process's token (the first of RAY_AUTH_TOKEN,
    RAY_AUTH_TOKEN_PATH=FILE and ~/.ray/auth_token that is set), and whether a token is
    there."""
    if os.environ.get("RAY_AUTH_TOKEN"):
        return "RAY_AUTH_TOKEN", bool(os.environ["RAY_AUTH_TOKEN"].strip())
    named = os.environ.get("RAY_AUTH_TOKEN_PATH")
    if named:
        return f"RAY_AUTH_TOKEN_PATH={named}", _holds_a_token(Path(named))
    return IN_HOME, _holds_a_token(Path.home() / TOKEN_FILE)


def _fix(source: str) -> str:
    """How to give this process the head's token, where Ray takes it from."""
    if source == "RAY_AUTH_TOKEN":
        return f"set RAY_AUTH_TOKEN to {HEAD_TOKEN}"
    if source == IN_HOME:
        return f"copy {HEAD_TOKEN} to {IN_HOME} on this machine"
    return f"copy {HEAD_TOKEN} into that file"


def refusal(address: str | None) -> str:
    """Why Ray refused this driver (its AuthenticationError), and the fix: one line."""
    where = f"--address {address}" if address else "the local Ray instance"
    source, found = token_source()
    if not found and source != IN_HOME:
        return f"{source}: no Ray token there: {_fix(source)} ({DOCS})"
    if _auth_disabled():
        return (f"{where}: the Ray cluster asks for its token, and this driver runs with "
                f"RAY_AUTH_MODE=disabled: unset RAY_AUTH_MODE and {_fix(source)} ({DOCS})")
    if not found:
        return (f"{where}: no Ray token on this machine ({IN_HOME}, RAY_AUTH_TOKEN, "
                f"RAY_AUTH_TOKEN_PATH), and the cluster asks for one: {_fix(source)} ({DOCS})")
    return (f"{where}: the Ray cluster refused this machine's token (from {source}): "
            f"{_fix(source)}; or, for a cluster started with RAY_AUTH_MODE=disabled, set "
            f"RAY_AUTH_MODE=disabled here too ({DOCS})")
