"""Decodes the service's CBOR answers with the `cbor2` client library and compares each with the
JSON answer to the same request, number for number (bit for bit as IEEE 754 binary64).

    python scripts/cbor_client_check.py DIR

DIR holds pairs NAME.json / NAME.cbor (tests/it/api/negotiate.rs writes them). Sample arrays must
come as RFC 8746 typed arrays (tag 86, float64 little-endian), which are mapped, not parsed:
`array('d', bytes)` (a numpy client would use `numpy.frombuffer(b, '<f8')`). Prints one summary
line and exits 0, or prints every difference and exits 1.
"""

import array
import importlib.metadata
import json
import pathlib
import struct
import sys

import cbor2

TAG_F64_LE = 86
SAMPLE_ARRAYS = ("positions", "velocities", "accelerations", "effort")


class Typed(list):
    """A list of floats that came as a tag-86 typed array."""


def tag_hook(tag, _immutable):
    """cbor2 6's tag hook (tag, immutable): tag 86 becomes the floats of its bytes."""
    if tag.tag == TAG_F64_LE:
        if not isinstance(tag.value, bytes) or len(tag.value) % 8:
            raise ValueError(f"tag 86 over {type(tag.value).__name__} of {len(tag.value)} bytes")
        values = array.array("d", tag.value)
        if sys.byteorder == "big":
            values.byteswap()
        return Typed(values)
    return tag


def bits(x):
    return struct.pack("<d", x)


def compare(j, c, path, errors, stats):
    if isinstance(j, dict):
        if not isinstance(c, dict):
            errors.append(f"{path}: JSON object, CBOR {type(c).__name__}")
            return
        if list(j) != list(c):
            errors.append(f"{path}: members {list(j)} in JSON, {list(c)} in CBOR")
            return
        for key in j:
            child = f"{path}.{key}"
            if key in SAMPLE_ARRAYS and path.endswith("]") and ".points[" in path:
                if not isinstance(c[key], Typed):
                    errors.append(f"{child}: not a tag-86 typed array in CBOR")
                    continue
                stats["typed"] += 1
            compare(j[key], c[key], child, errors, stats)
    elif isinstance(j, list):
        if not isinstance(c, list) or len(j) != len(c):
            errors.append(f"{path}: JSON array of {len(j)}, CBOR {type(c).__name__} of {len(c) if isinstance(c, list) else '-'}")
            return
        for i, (a, b) in enumerate(zip(j, c)):
            compare(a, b, f"{path}[{i}]", errors, stats)
    elif isinstance(j, bool) or j is None or isinstance(j, str):
        if j != c or type(j) is not type(c):
            errors.append(f"{path}: {j!r} in JSON, {c!r} in CBOR")
    elif isinstance(j, float):
        if not isinstance(c, float) or bits(j) != bits(c):
            errors.append(f"{path}: {j!r} in JSON, {c!r} in CBOR")
        stats["numbers"] += 1
    elif isinstance(j, int):
        if type(c) is not int or j != c:
            errors.append(f"{path}: {j!r} in JSON, {c!r} in CBOR")
        stats["numbers"] += 1
    else:
        errors.append(f"{path}: unexpected JSON value {j!r}")


def main():
    directory = pathlib.Path(sys.argv[1])
    errors = []
    stats = {"answers": 0, "numbers": 0, "typed": 0}
    for json_path in sorted(directory.glob("*.json")):
        cbor_path = json_path.with_suffix(".cbor")
        with open(json_path, "rb") as f:
            j = json.load(f)
        with open(cbor_path, "rb") as f:
            data = f.read()
        c = cbor2.loads(data, tag_hook=tag_hook)
        compare(j, c, json_path.stem, errors, stats)
        stats["answers"] += 1
    for e in errors[:50]:
        print(e)
    if errors:
        print(f"{len(errors)} differences")
        sys.exit(1)
    print(
        f"cbor2 {importlib.metadata.version('cbor2')}: "
        f"answers={stats['answers']} numbers={stats['numbers']} typed_arrays={stats['typed']}"
    )


if __name__ == "__main__":
    main()
