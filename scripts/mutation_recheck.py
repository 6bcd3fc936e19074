"""Re-run surviving mutants against new tests, in one process, without a full mutmut run.

Run from the ``mutants/`` folder of a copy left by ``scripts/mutation.sh`` after copying the
new test files into it::

    python scripts/mutation_recheck.py ../survivors.txt tests/engine/stability/test_x_mutants.py

Prints ``killed NAME`` or ``SURVIVED NAME`` per mutant (a baseline run without a mutant must
pass first). See docs/testing.md.
"""

from __future__ import annotations

import contextlib
import io
import sys

import pytest
from mutmut.mutation.trampoline import set_mutant_under_test


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    names = open(argv[0]).read().split()
    args = ["-q", "-x", "-p", "no:cacheprovider", "--no-header", "--timeout=120", *argv[1:]]
    set_mutant_under_test("")
    with contextlib.redirect_stdout(io.StringIO()):
        rc = int(pytest.main(args))
    if rc != 0:
        print(f"the tests fail without a mutant (pytest exit {rc}): fix them first", file=sys.stderr)
        return 1
    survived = 0
    for name in names:
        set_mutant_under_test(name)
        with contextlib.redirect_stdout(io.StringIO()):
            rc = int(pytest.main(args))
        survived += rc == 0
        print(("SURVIVED " if rc == 0 else "killed ") + name, flush=True)
    print(f"{len(names) - survived} of {len(names)} killed", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
