"""Checks that rlilc_wire.py's ctypes structures lay out exactly as the Rust wire types do.

    rlilc contract export --json | python check_wire.py

The JSON comes from the Rust definitions (offset_of!, size_of); this compares every type's
iceoryx2 name, size and alignment, and every field's offset and size, with what ctypes makes
of the generated classes. Exit 0 when all agree; 1, naming each difference, when not.
"""

import ctypes
import json
import sys

import rlilc_wire as wire


def main() -> int:
    contract = json.load(sys.stdin)
    problems = []
    for t in contract["types"]:
        cls = getattr(wire, t["rust_name"], None)
        if cls is None:
            problems.append(f"{t['rust_name']}: no class in rlilc_wire.py")
            continue
        if cls.type_name() != t["type_name"]:
            problems.append(f"{t['rust_name']}: type name {cls.type_name()!r}, Rust says {t['type_name']!r}")
        if (ctypes.sizeof(cls), ctypes.alignment(cls)) != (t["size"], t["align"]):
            problems.append(
                f"{t['rust_name']}: size/align {ctypes.sizeof(cls)}/{ctypes.alignment(cls)}, Rust says {t['size']}/{t['align']}"
            )
        python_fields = [name for name, _ in cls._fields_]
        rust_fields = [f["name"] for f in t["fields"]]
        if python_fields != rust_fields:
            problems.append(f"{t['rust_name']}: fields {python_fields}, Rust has {rust_fields}")
            continue
        for f in t["fields"]:
            field = getattr(cls, f["name"])
            if (field.offset, field.size) != (f["offset"], f["size"]):
                problems.append(
                    f"{t['rust_name']}.{f['name']}: offset/size {field.offset}/{field.size}, Rust says {f['offset']}/{f['size']}"
                )
    for name, table in (("state_flags", wire.StateFlags), ("command_flags", wire.CommandFlags)):
        for flag in contract[name]:
            if getattr(table, flag["name"], None) != flag["bit"]:
                problems.append(f"{name}.{flag['name']} is not {flag['bit']}")
    for p in problems:
        print(p)
    print(f"{len(contract['types'])} types checked, {len(problems)} differences")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
