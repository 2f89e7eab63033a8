"""docs/config.md, written from config_keys.KEYS and the built-in configs: `python -m voxelnet_keras.config_doc`."""
import json
import sys
from pathlib import Path

from .config import CONFIG_DIR, PAPER, built_in, load_config
from .config_keys import KEYS, NOT_GIVEN, value_at

DOC = Path(__file__).resolve().parents[1] / "docs" / "config.md"


def markdown():
    """docs/config.md: every key with its type, range or choices, the `paper` default and each built-in
    config's value where it differs."""
    names = built_in()
    configs = {n: load_config(n) for n in names}
    paper = configs[PAPER]

    def value(config, key):
        v = value_at(config, key.keys)
        return None if v is NOT_GIVEN else v
    def show(v):
        text = json.dumps(v)
        return f"`{text if len(text) <= 60 else text[:56] + ' ...'}`"
    kind = lambda v: {bool: "true/false", int: "number", float: "number", str: "string", list: "list",
                      dict: "section", type(None): "number or null"}[type(v)]
    others = [n for n in names if n != PAPER]
    lines = ["# Config reference", "",
             "Generated from `voxelnet_keras/config_keys.py` by `python -m voxelnet_keras.config_doc` (a test "
             "fails when they differ). A config is JSON: `\"base\"` names the config it changes, and only the "
             "keys it changes follow; every key below is checked when the config loads (unknown keys, with the "
             "nearest valid name; values of another kind; ranges, choices and the rules between keys).", "",
             "Adding a key means one row in `KEYS` (its meaning, range or choices, the version it came in and, "
             "for a new version, what older runs meant by it) with its default, the `paper` config's value "
             "(the `paper` config is the table's defaults), and the code that uses it. For example, "
             "`Key(\"inference.min_height\", \"boxes lower than this many metres are dropped\", default=0.0, "
             "range=(0, None), added=7, before=0.0)`: the config version becomes 7 (the newest key's), and run "
             "configs of version 6 read as 0.0.", "",
             "| key | meaning | type | range or choices | `paper` | " + " | ".join(f"`{n}`" for n in others)
             + " | since |", "| --- | --- | --- | --- | --- | " + " | ".join("---" for _ in others) + " | --- |"]
    for key in KEYS:
        if key.path == "base":
            lines.append(f"| `base` | {key.meaning} | string | a config name or path | - | "
                         + " | ".join(f"`{json.loads((CONFIG_DIR / f'{n}.json').read_text()).get('base', '-')}`"
                                      for n in others) + " | 1 |")
            continue
        default = value(paper, key)
        limits = (f"{key.range[0]} to {'any' if key.range[1] is None else key.range[1]}" if key.range else
                  ", ".join(f"`{c}`" for c in key.choices) if key.choices else "")
        cells = [show(value(configs[n], key)) if value(configs[n], key) != default else "" for n in others]
        since = f"{key.added} (older runs: `{json.dumps(key.before)}`)" if key.added > 1 else "1"
        lines.append(f"| `{key.path}` | {key.meaning} | {kind(default)} | {limits} | {show(default)} | "
                     + " | ".join(cells) + f" | {since} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    DOC.write_text(markdown())
    print(f"wrote {DOC}", file=sys.stderr)
