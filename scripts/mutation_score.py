"""Score per module from `mutmut results --all true` (make mutation): killed / total, and every survivor.

Killed counts mutants the tests failed on and those that timed out (a mutant that hangs the loop is caught);
total counts every mutant that was run. Mutants outside the run ("not checked") are left out.
"""

import sys
from collections import defaultdict

KILLED = {"killed", "timeout"}


def main(path: str) -> int:
    counts = defaultdict(lambda: defaultdict(int))
    survivors = []
    for line in open(path, encoding="utf-8"):
        name, _, status = line.strip().rpartition(": ")
        if not name or status == "not checked":
            continue
        module = name.split(".x", 1)[0]
        counts[module][status] += 1
        if status not in KILLED:
            survivors.append(f"{status:>12}  {name}")
    for module, by_status in sorted(counts.items()):
        total = sum(by_status.values())
        killed = sum(n for s, n in by_status.items() if s in KILLED)
        detail = ", ".join(f"{s} {n}" for s, n in sorted(by_status.items()))
        print(f"{module:24s} {killed:4d} / {total:4d} killed ({100 * killed / total:5.1f} %)  [{detail}]")
    print("\n".join(survivors))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
