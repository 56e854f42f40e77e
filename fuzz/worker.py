"""The fuzz worker: runs a target on a list of input files, in this process, reporting each input's start
and end to the runner on a pipe, so that the runner knows which input a crash or a hang belongs to.

    python -m fuzz.worker TARGET FD LISTING START

Protocol (one line each, on file descriptor FD): "S i" before input i, then "D i" when it returned, "R i"
when it raised one of the target's expected exceptions (refused), "X i TYPE" after any other exception (its
traceback is written beside the input as <input>.traceback). The address space is limited to
$MOJITO_FUZZ_RLIMIT_AS bytes (0: none), except under AddressSanitizer, which reserves terabytes of shadow
memory and limits allocations itself.
"""

from __future__ import annotations

import os
import resource
import sys
import traceback
from pathlib import Path

from fuzz.targets import resolve


def limit_address_space() -> None:
    limit = int(os.environ.get("MOJITO_FUZZ_RLIMIT_AS", 3 << 30))
    if limit > 0 and "libasan" not in os.environ.get("LD_PRELOAD", ""):
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


def main(argv: list[str]) -> int:
    name, fd, listing, start = argv[0], int(argv[1]), Path(argv[2]), int(argv[3])
    limit_address_space()
    target = resolve(name)
    paths = listing.read_text().splitlines()
    with os.fdopen(fd, "w", buffering=1) as out:
        for i in range(start, len(paths)):
            data = Path(paths[i]).read_bytes()
            out.write(f"S {i}\n")
            out.flush()
            try:
                target.run(data)
            except target.expected:
                out.write(f"R {i}\n")
            except BaseException as e:  # MemoryError, SystemExit, a failed oracle assertion: all findings
                Path(paths[i] + ".traceback").write_text(traceback.format_exc())
                out.write(f"X {i} {type(e).__name__}\n")
            else:
                out.write(f"D {i}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
