"""Small reusable pydantic field types for request bodies.

PostgreSQL cannot store the NUL character (U+0000) in text or JSON; SQLite can. To give the
same answer on both backends, request text refuses it up front (a 422 naming the field),
and the error handler maps any remaining database ``DataError`` to 422 as well.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import AfterValidator, Field


def no_nul(value: str) -> str:
    if "\x00" in value:
        raise ValueError("text must not contain the NUL character (U+0000)")
    return value


def no_nul_anywhere(value: Any) -> Any:
    """Check every string (keys too) inside a JSON value."""
    if isinstance(value, str):
        no_nul(value)
    elif isinstance(value, dict):
        for k, v in value.items():
            no_nul(str(k))
            no_nul_anywhere(v)
    elif isinstance(value, list):
        for v in value:
            no_nul_anywhere(v)
    return value


#: The OpenAPI pattern of text without NUL (documentation only: the check is ``no_nul``, whose
#: message names the character; fuzzers read it, tests/api/test_schemathesis.py).
NO_NUL_PATTERN = r"^[^\u0000]*$"

#: Text without NUL characters.
Text = Annotated[str, Field(json_schema_extra={"pattern": NO_NUL_PATTERN}), AfterValidator(no_nul)]
#: A channel, state or object name: 1 to 200 characters, no NUL.
Name = Annotated[str, Field(min_length=1, max_length=200, json_schema_extra={"pattern": NO_NUL_PATTERN}),
                 AfterValidator(no_nul)]
#: Free JSON metadata whose strings contain no NUL (the keys' rule is in the schema; the values'
#: would need a recursive schema, so it is said in words).
JSONObject = Annotated[dict[str, Any], Field(json_schema_extra={"propertyNames": {"pattern": NO_NUL_PATTERN}}),
                       AfterValidator(no_nul_anywhere)]
#: A database id (PostgreSQL INTEGER).
MAX_ID = 2**31 - 1
