"""A tiny generated report project (plan, navbar, notebooks with a figure, a failure, a skip); ``python -m analysis.site.demo OUT`` builds it."""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import nbformat

from runners.atomic_io import atomic_write_bytes, atomic_write_text

DEMO_FIGURE_ID = "fig-demo-line"
KERNELSPEC = {"name": "python3", "display_name": "Python 3", "language": "python"}
# A 1x1 transparent PNG, referenced from a markdown cell by a path relative to the notebooks folder.
TINY_PNG = bytes.fromhex("89504e470d0a1a0a0000000d4948445200000001000000010806000000"
                         "1f15c4890000000d49444154789c6360000002000100e5270de40000000049454e44ae426082")

QUARTO_YML = """\
project:
  type: website
website:
  title: Demo report
  navbar:
    left:
      - href: index.qmd
        text: Home
      - text: Section A
        menu:
          - {href: alpha.ipynb, text: Alpha}
          - {href: beta.ipynb, text: Beta}
      - text: Section B
        menu:
          - {href: gamma.ipynb, text: Gamma}
          - {href: delta.ipynb, text: Delta}
"""

PLAN_YML = """\
pages:
  - notebook: alpha.ipynb
    parameters: {n_points: 7, label: demo, figures_dir: ../figures}
  - notebook: beta.ipynb
  - notebook: gamma.ipynb
  - notebook: delta.ipynb
    requires: [archive]
"""

INDEX_QMD = "---\ntitle: Demo report\n---\n\nA generated two-notebook report.\n"


@dataclass(frozen=True)
class DemoProject:
    """Paths of a generated demo project."""

    root: Path
    plan: Path
    quarto_config: Path
    index: Path
    notebooks_dir: Path
    figures_dir: Path
    executed_dir: Path
    site_dir: Path


def _notebook(cells: list) -> nbformat.NotebookNode:
    nb = nbformat.v4.new_notebook(cells=cells)
    nb.metadata["kernelspec"] = dict(KERNELSPEC)
    return nb


def alpha_notebook() -> nbformat.NotebookNode:
    """A page with parameters, Quarto-only markdown, a saved figure with sidecar and a plain inline figure."""
    v4 = nbformat.v4
    return _notebook([
        v4.new_markdown_cell(
            "# Alpha\n\nA demo page. The line is in @fig-demo-line.\n\n"
            "::: {.callout-note title=\"About\"}\nThis is a callout.\n:::\n\n"
            f"{{{{< embed alpha.ipynb#{DEMO_FIGURE_ID} >}}}}\n\n{{{{< pagebreak >}}}}\n\n![diagram](diagram.png)"),
        v4.new_code_cell('n_points = 3\nlabel = "x"\nfigures_dir = "figures"', metadata={"tags": ["parameters"]}),
        v4.new_code_cell("import matplotlib.pyplot as plt\nfrom analysis.core.provenance import save_figure"),
        v4.new_code_cell("fig, ax = plt.subplots(figsize=(3, 2))\nax.plot(range(n_points))\n"
                         f"sidecar = save_figure(fig, \"{DEMO_FIGURE_ID}\", notebook=\"alpha.ipynb\", "
                         "parameters={\"n_points\": n_points, \"label\": label, \"figures_dir\": figures_dir}, "
                         "inputs=[\"diagram.png\"], caption=\"A demo line\", out_dir=figures_dir)"),
        v4.new_code_cell("fig2, ax2 = plt.subplots(figsize=(3, 2))\nax2.bar([1, 2], [n_points, 1]);"),
    ])


def beta_notebook() -> nbformat.NotebookNode:
    """A page whose second code cell raises."""
    v4 = nbformat.v4
    return _notebook([v4.new_markdown_cell("# Beta\n\nThis page fails on purpose."),
                      v4.new_code_cell("value = 1", metadata={"tags": ["parameters"]}),
                      v4.new_code_cell("raise ValueError(\"demo failure\")")])


def delta_notebook() -> nbformat.NotebookNode:
    """A page that needs the archive (skipped when it is not available)."""
    v4 = nbformat.v4
    return _notebook([v4.new_markdown_cell("# Delta\n\nNeeds the archive."),
                      v4.new_code_cell('archive = ""', metadata={"tags": ["parameters"]}),
                      v4.new_code_cell("archive")])


def write_demo_project(folder: str | Path) -> DemoProject:
    """Write the demo project under ``folder`` (gamma.ipynb is deliberately absent)."""
    root = Path(folder).resolve()
    notebooks = root / "notebooks"
    atomic_write_text(root / "_quarto.yml", QUARTO_YML)
    atomic_write_text(root / "index.qmd", INDEX_QMD)
    atomic_write_text(notebooks / "report_plan.yml", PLAN_YML)
    atomic_write_bytes(notebooks / "diagram.png", TINY_PNG)
    for name, nb in {"alpha": alpha_notebook(), "beta": beta_notebook(), "delta": delta_notebook()}.items():
        atomic_write_text(notebooks / f"{name}.ipynb", nbformat.writes(nb))
    return DemoProject(root=root, plan=notebooks / "report_plan.yml", quarto_config=root / "_quarto.yml",
                       index=root / "index.qmd", notebooks_dir=notebooks, figures_dir=root / "figures",
                       executed_dir=root / "executed", site_dir=root / "_site")


def main(argv: list[str] | None = None) -> int:
    from analysis import report_build
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m analysis.site.demo OUT_FOLDER", file=sys.stderr)
        return 2
    demo = write_demo_project(args[0])
    return report_build.main([
        "--plan", str(demo.plan), "--quarto-config", str(demo.quarto_config), "--index", str(demo.index),
        "--executed-dir", str(demo.executed_dir), "--figures-dir", str(demo.figures_dir),
        "--site-dir", str(demo.site_dir), "--renderer", "offline", "--archive", str(demo.root / "no-archive")])


if __name__ == "__main__":
    sys.exit(main())
