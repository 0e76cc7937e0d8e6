"""Write ``docs/api.md``, the API reference, from the docstrings of jaxcal's public names.

    python docs/generate_api.py            # rewrite docs/api.md
    python docs/generate_api.py --check    # exit 1 if docs/api.md is out of date

``tests/test_api.py`` runs the check, so the page cannot drift from the code.
"""

import inspect
import os
import re
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

import jaxcal  # noqa: E402
import jaxcal.design  # noqa: E402
import jaxcal.measurements  # noqa: E402
import jaxcal.study  # noqa: E402
import jaxcal.testing  # noqa: E402

MODULES = (
    ("jaxcal", jaxcal, "Everything a user calls: models, kinematics, identification, files."),
    ("jaxcal.design", jaxcal.design, "Design studies: where to measure, and what to build."),
    ("jaxcal.measurements", jaxcal.measurements, "Instruments beyond the pose: points, their coordinates, a ballbar; your own by name."),
    ("jaxcal.study", jaxcal.study, "The reference study (`jaxcal reproduce`) as functions."),
    ("jaxcal.testing", jaxcal.testing, "The contracts every manipulator and every instrument pass."),
)


def _kind(value) -> str:
    if inspect.isclass(value):
        return "class"
    if callable(value):
        return "function"
    if inspect.ismodule(value):
        return "module"
    return "constant"


def _signature(name, value) -> str:
    try:
        signature = f"{name}{inspect.signature(value)}"
    except (TypeError, ValueError):
        return name
    return re.sub(r" at 0x[0-9a-f]+", "", signature)  # no memory addresses: the page is stable


def _doc(value) -> str:
    if inspect.ismodule(value):
        return (inspect.getdoc(value) or "").split("\n\n")[0]
    if _kind(value) == "constant":
        return f"`{value!r}`" if len(repr(value)) < 200 else f"a {type(value).__name__}"
    return inspect.getdoc(value) or ""


def page() -> str:
    lines = [
        "# jaxcal API reference",
        "",
        "Generated from the docstrings by `python docs/generate_api.py`; `tests/test_api.py` checks",
        "that it is up to date. SI units throughout (m, rad).",
        "",
    ]
    for module_name, module, summary in MODULES:
        lines += [f"## `{module_name}`", "", summary, ""]
        for name in module.__all__:
            value = getattr(module, name)
            kind = _kind(value)
            title = _signature(name, value) if kind in ("class", "function") else name
            lines += [f"### `{title}`", "", f"*{kind}*", ""]
            doc = _doc(value).strip()
            if doc:
                lines += [doc, ""]
    return "\n".join(lines).rstrip() + "\n"


def main(argv) -> int:
    path = os.path.join(HERE, "api.md")
    text = page()
    if "--check" in argv:
        with open(path, encoding="utf-8") as handle:
            current = handle.read()
        if current != text:
            print("docs/api.md is out of date: run python docs/generate_api.py", file=sys.stderr)
            return 1
        return 0
    with open(path, "w", encoding="utf-8") as handle:
        handle.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
