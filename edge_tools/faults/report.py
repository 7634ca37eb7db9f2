"""One fuzzer's outcome: how many inputs it tried, and how many crashed, hung or were wrongly
accepted (an absurd or corrupt input that reached a result marked valid)."""

from __future__ import annotations

from dataclasses import dataclass, field

MAX_EXAMPLES = 5


@dataclass
class FuzzReport:
    """Counts of one seeded fuzz run. ``examples`` keeps the first few failing inputs (repr,
    truncated) with what went wrong, so a failure can be reproduced from the report alone."""

    name: str
    seed: int
    inputs: int = 0
    crashes: int = 0
    hangs: int = 0
    wrong_accepts: int = 0
    seconds: float = 0.0
    examples: list[str] = field(default_factory=list)

    def fail(self, kind: str, data, detail: str) -> None:
        """Count one failure of ``kind`` ('crashes', 'hangs' or 'wrong_accepts')."""
        setattr(self, kind, getattr(self, kind) + 1)
        if len(self.examples) < MAX_EXAMPLES:
            self.examples.append(f"{kind}: {detail}: {repr(data)[:200]}")

    @property
    def clean(self) -> bool:
        return self.crashes == 0 and self.hangs == 0 and self.wrong_accepts == 0

    def to_json(self) -> dict:
        return {"name": self.name, "seed": self.seed, "inputs": self.inputs, "crashes": self.crashes,
                "hangs": self.hangs, "wrong_accepts": self.wrong_accepts, "seconds": round(self.seconds, 2),
                "examples": list(self.examples)}


def fuzz_main(description: str, fuzz, argv=None, extras: dict | None = None) -> int:
    """The command line of a fuzzer module: ``--seed``, ``--budget`` (s); ``extras``: more flags,
    ``{flag: (argparse keywords, handler(value) -> JSON-ready result)}``, one of which may replace
    the fuzz run. Prints JSON; exit 1 where the fuzz run found anything."""
    import argparse
    import json

    p = argparse.ArgumentParser(description=description)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--budget", type=float, default=10.0, help="seconds (default 10)")
    for flag, (kwargs, _) in (extras or {}).items():
        p.add_argument(flag, **kwargs)
    args = p.parse_args(argv)
    for flag, (_, handler) in (extras or {}).items():
        value = getattr(args, flag.lstrip("-").replace("-", "_"))
        if value:
            print(json.dumps(handler(value), indent=1))
            return 0
    report = fuzz(args.seed, args.budget)
    print(json.dumps(report.to_json(), indent=1))
    return 0 if report.clean else 1
