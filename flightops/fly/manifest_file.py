"""Reading a JSON manifest (a mission's sorties, a fleet) with one clear error for each way it can be wrong."""

from __future__ import annotations

import json
from pathlib import Path

from flightops.errors import InputError


def load_manifest(path: str | Path, what: str, format_name: str) -> dict:
    """The JSON object of the manifest at ``path`` whose ``format`` is ``format_name``.

    what : how the errors name it ("mission manifest", "fleet manifest").

    Raises
    ------
    InputError
        Naming the file: missing, unreadable, not JSON, or not of ``format_name``.
    """
    source = str(path)
    try:
        document = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise InputError(source, "", f"an existing {what}", "no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(source, "", f"a {what} (JSON)", str(exc)) from None
    if not isinstance(document, dict) or document.get("format") != format_name:
        got = document.get("format") if isinstance(document, dict) else type(document).__name__
        raise InputError(source, "format", f"'{format_name}'", got)
    return document
