"""`denoisebench denoisers`: list the registered denoisers with their parameters."""
from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("denoisers", help="list the registered denoisers, their parameters and defaults")
    p.add_argument("--json", action="store_true", help="print the descriptions as JSON")
    p.set_defaults(func=main)


def main(args) -> int:
    import json

    from denoisebench.denoisers import registry

    found = registry.available()
    if args.json:
        print(json.dumps({n: (_describe(c) if isinstance(c, type) else {"error": str(c)}) for n, c in found.items()},
                         indent=1))
        return 0
    for name, cls in found.items():
        if not isinstance(cls, type):
            print(f"{name}: unavailable ({cls})")
            continue
        why = _why(cls)
        marks = ", ".join(cls.describe().get("marks", []))
        print(f"{name}: {cls.summary}" + (f"  [{marks}]" if marks else ""))
        if why:
            print(f"    unavailable: {why}")
        for p in cls.params:
            d = p.describe()
            default = ",".join(map(str, d["default"])) if isinstance(d["default"], list) else d["default"]
            src = f"  [{p.source}]" if p.source else ""
            if p.tuned_on:
                src += f"  (tuned on {', '.join(p.tuned_on)})"
            print(f"    {p.name} = {default}  ({d['type']}) {p.doc}{src}")
        if cls.inputs:
            print(f"    needs: {', '.join(cls.inputs)}")
    return 0


def _why(cls) -> str | None:
    check = getattr(cls, "unavailable", None)
    return check() if check is not None else None


def _describe(cls) -> dict:
    d = cls.describe()
    why = _why(cls)
    if why:
        d["unavailable"] = why
    return d
