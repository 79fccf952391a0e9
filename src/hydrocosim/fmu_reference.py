"""The FMU reference tables of docs/fmus.md, printed from the model declarations (hydrocosim.models), so that
the documentation cannot drift from what the FMUs declare.

    python -m hydrocosim.fmu_reference docs/fmus.md      # rewrite the tables in place
"""
import re
import sys

from .models import MODELS

EXAMPLE_SIZE = 3  # the tables show the sized models with 3 links or channels


def markdown_table(variables):
    """The variables as a Markdown table, arrays folded into one row (x[1..3], L[k,1..3])."""
    groups = {}
    for var in variables:
        base = var.name.split("[")[0]
        groups.setdefault((base, var.causality), []).append(var)
    rows = ["| variable | causality | unit | default | description |", "|---|---|---|---|---|"]
    for (base, causality), members in groups.items():
        first = members[0]
        indices = [tuple(int(i) for i in re.findall(r"\d+", v.name[len(base):])) for v in members]
        if not indices[0]:
            name = base
        elif len(indices[0]) == 1:
            name = f"{base}[1..{max(i[0] for i in indices)}]"
        else:
            name = f"{base}[1..{max(i[0] for i in indices)},1..{max(i[1] for i in indices)}]"
        text = re.sub(r",? (component )?[xyzrp]$", "", first.description)
        if len(members) > 1:
            text = re.sub(r"\b(joint|link|channel|point) 1\b", r"\1 k", text).replace("[1]", "[k]")
        text = text.replace("frame 1", "frame k").replace("C_1", "C_k").replace("L_0", "L_{k-1}").replace(
            "frame 0", "frame k-1") if len(members) > 1 else text
        starts = [f"{v.start:g}" for v in members]
        if causality == "output":
            default = ""
        elif len(set(starts)) == 1:
            default = starts[0]
        else:
            default = "(" + ", ".join(starts[:9]) + (", ..." if len(starts) > 9 else "") + ")"
        rows.append(f"| `{name}` | {causality} | {first.unit} | {default} | {text} |")
    return "\n".join(rows)


def heading(spec):
    """The docs heading of a model's table."""
    if spec.size_key is None:
        return f"### {spec.name}"
    return f"### {spec.name} (n {spec.size_key}; the table shows n = {EXAMPLE_SIZE})"


def tables():
    """{heading: table} of every registered model."""
    return {heading(spec): markdown_table(spec.declare(EXAMPLE_SIZE if spec.size_key else None))
            for spec in MODELS.values()}


def update(path):
    """Rewrite the table under each model's heading in the Markdown file at path."""
    with open(path, encoding="utf-8") as f:
        text = f.read()
    for head, table in tables().items():
        start = text.index("| variable |", text.index(head))
        end = start
        while end < len(text) and text[end] == "|":
            end = text.index("\n", end) + 1
        text = text[:start] + table + "\n" + text[end:]
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)


if __name__ == "__main__":
    update(sys.argv[1] if len(sys.argv) > 1 else "docs/fmus.md")
