"""Renders the notebooks with their outputs into ``docs/notebooks/`` (Markdown and PNG figures).

The notebooks in ``notebooks/`` are stored without outputs; this script runs each one top to
bottom in a fresh kernel (nbclient, the ``python3`` kernel of this interpreter) and writes
``docs/notebooks/<name>.md``, which a code host shows with its figures
(``docs/notebooks/<name>_files/figure_N.png``). Run it from the repository root::

    .venv/bin/python docs/render_notebooks.py            # full study sizes (long on a CPU)
    .venv/bin/python docs/render_notebooks.py --small    # JAXAVOID_SMALL=1: the test sizes

The notebooks draw with matplotlib's Agg backend, which displays nothing; after every code cell
the script shows the figures the cell left open as PNG outputs of that cell, then closes them.
"""

from __future__ import annotations

import argparse
import base64
import os
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "docs" / "notebooks"
FIGURES = """\
import io as _io
import matplotlib.pyplot as _plt
from IPython.display import Image as _Image, display as _display
for _n in _plt.get_fignums():
    _buf = _io.BytesIO()
    _plt.figure(_n).savefig(_buf, format="png", dpi=90, bbox_inches="tight")
    _display(_Image(_buf.getvalue()))
_plt.close("all")
"""
TAG = "render-figures"


def _with_figure_cells(nb, nbformat):
    cells = []
    for cell in nb.cells:
        cells.append(cell)
        if cell.cell_type == "code":
            cells.append(nbformat.v4.new_code_cell(FIGURES, metadata={"tags": [TAG]}))
    nb.cells = cells
    return nb


def _merge_figure_cells(nb):
    """Moves the figure cells' outputs onto the code cell before each, and drops them."""
    out = []
    for cell in nb.cells:
        if TAG in cell.get("metadata", {}).get("tags", []):
            out[-1].outputs.extend(cell.outputs)
        else:
            out.append(cell)
    nb.cells = out
    return nb


def _text(output) -> str | None:
    if output.output_type == "stream":
        return output.text
    if output.output_type in ("execute_result", "display_data"):
        data = output.get("data", {})
        if "image/png" not in data and "text/plain" in data:
            return data["text/plain"]
    if output.output_type == "error":
        return "\n".join(output.traceback)
    return None


def to_markdown(nb, name: str, files: Path, small: bool = False) -> str:
    """The executed notebook as Markdown; PNG outputs are written to ``files``."""
    parts, n_fig = [], 0
    for cell in nb.cells:
        if cell.cell_type == "markdown":
            parts.append(cell.source)
        elif cell.cell_type == "code":
            parts.append(f"```python\n{cell.source}\n```")
            for output in cell.outputs:
                png = output.get("data", {}).get("image/png") if "data" in output else None
                if png:
                    n_fig += 1
                    files.mkdir(parents=True, exist_ok=True)
                    figure = files / f"figure_{n_fig}.png"
                    figure.write_bytes(base64.b64decode(png))
                    parts.append(f"![figure {n_fig}]({files.name}/{figure.name})")
                    continue
                text = _text(output)
                if text and text.strip():
                    parts.append("```text\n" + text.rstrip("\n") + "\n```")
    size = "the quick test sizes (--small, JAXAVOID_SMALL=1)" if small else "the full sizes"
    head = (f"<!-- rendered from notebooks/{name}.ipynb by docs/render_notebooks.py -->\n\n"
            f"*Rendered with its outputs from `notebooks/{name}.ipynb` at {size} by "
            f"`docs/render_notebooks.py`.*")
    return head + "\n\n" + "\n\n".join(parts) + "\n"


def render(path: Path, small: bool) -> Path:
    import nbclient
    import nbformat

    nb = _with_figure_cells(nbformat.read(path, as_version=4), nbformat)
    env_before = dict(os.environ)
    os.environ["MPLBACKEND"] = "Agg"
    if small:
        os.environ["JAXAVOID_SMALL"] = "1"
    else:
        os.environ.pop("JAXAVOID_SMALL", None)
    try:
        client = nbclient.NotebookClient(nb, timeout=3600, kernel_name="python3",
                                         resources={"metadata": {"path": str(ROOT)}})
        client.execute()
    finally:
        os.environ.clear()
        os.environ.update(env_before)
    nb = _merge_figure_cells(nb)
    files = OUT / f"{path.stem}_files"
    shutil.rmtree(files, ignore_errors=True)
    md = OUT / f"{path.stem}.md"
    OUT.mkdir(parents=True, exist_ok=True)
    md.write_text(to_markdown(nb, path.stem, files, small), encoding="utf-8")
    return md


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--small", action="store_true", help="the test sizes (JAXAVOID_SMALL=1)")
    p.add_argument("names", nargs="*", help="notebook names (default: all)")
    args = p.parse_args(argv)
    paths = sorted((ROOT / "notebooks").glob("*.ipynb"))
    if args.names:
        paths = [q for q in paths if q.stem in args.names]
    for path in paths:
        t0 = time.perf_counter()
        md = render(path, args.small)
        print(f"wrote {md.relative_to(ROOT)} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
