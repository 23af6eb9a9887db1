"""Figure/table provenance sidecars: files written, hashes, command line, cell number under papermill."""
from __future__ import annotations

import json
import os
import shlex
import subprocess
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import nbformat  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from analysis.core import provenance  # noqa: E402
from runners.atomic_io import sha256_file  # noqa: E402


def _figure():
    fig, ax = plt.subplots(figsize=(2, 2))
    ax.plot([0, 1, 2], [2, 0, 1])
    return fig


def test_save_figure_writes_png_svg_and_sidecar(tmp_path):
    data_file = tmp_path / "inputs" / "a.txt"
    data_file.parent.mkdir()
    data_file.write_text("alpha\n")
    folder = tmp_path / "inputs" / "tree"
    (folder / "sub").mkdir(parents=True)
    (folder / "x.csv").write_text("1,2\n")
    (folder / "sub" / "y.csv").write_text("3,4\n")

    sidecar = provenance.save_figure(_figure(), "fig-unit-test", notebook="notebooks/demo.ipynb",
                                     parameters={"seq": "00", "severity": 3, "scale": 0.5, "families": ["fog"]},
                                     inputs=[data_file, folder], caption="A test", out_dir=tmp_path / "figs",
                                     display=False)
    png, svg, side = (tmp_path / "figs" / f"fig-unit-test.{ext}" for ext in ("png", "svg", "json"))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"<svg" in svg.read_bytes()
    on_disk = json.loads(side.read_text())
    assert on_disk == json.loads(json.dumps(sidecar))
    assert on_disk["id"] == "fig-unit-test" and on_disk["kind"] == "figure" and on_disk["caption"] == "A test"
    assert on_disk["outputs"]["png"]["sha256"] == sha256_file(png)
    assert on_disk["outputs"]["svg"]["sha256"] == sha256_file(svg)
    file_record, folder_record = on_disk["inputs"]
    assert file_record["kind"] == "file" and file_record["sha256"] == sha256_file(data_file)
    assert folder_record["kind"] == "folder" and folder_record["n_files"] == 2
    assert {e["path"]: e["sha256"] for e in folder_record["files"]} == {
        "x.csv": sha256_file(folder / "x.csv"), os.path.join("sub", "y.csv"): sha256_file(folder / "sub" / "y.csv")}
    assert on_disk["parameters"] == {"seq": "00", "severity": 3, "scale": 0.5, "families": ["fog"]}
    assert on_disk["code_version"]["source"] in {"git", "package"}
    assert on_disk["cell"] is None  # not inside a kernel
    assert on_disk["created"].endswith("+00:00")
    assert not list((tmp_path / "figs").glob("*.tmp")), "no temporary files left behind"


def test_command_line_types_parameters_for_papermill():
    command = provenance.papermill_command("notebooks/demo.ipynb",
                                           {"seq": "05", "severity": 3, "enabled": True, "grid": [1, 2], "none": None})
    words = shlex.split(command)
    assert words[:3] == [".venv/bin/python", "-m", "analysis.site.run_notebook"]
    assert words[3].endswith("demo.ipynb") and words[4].endswith("demo.ipynb")
    assert not any(w.startswith("/") for w in words), "no absolute build paths"
    pairs = {tuple(words[i:i + 3]) for i in range(len(words) - 2)}
    assert ("-r", "seq", "05") in pairs, "strings go through -r so '05' stays a string"
    assert ("-p", "severity", "3") in pairs and ("-p", "enabled", "True") in pairs and ("-p", "none", "None") in pairs
    assert "-y" in words and "grid: [1, 2]" in words


def test_figure_id_must_be_a_quarto_label(tmp_path):
    with pytest.raises(ValueError, match="Quarto label"):
        provenance.save_figure(_figure(), "Validity Plot", notebook="n.ipynb", parameters={}, inputs=[],
                               out_dir=tmp_path, display=False)
    with pytest.raises(ValueError, match="tbl-"):
        provenance.save_table(pd.DataFrame({"a": [1]}), "fig-not-a-table", notebook="n.ipynb", parameters={},
                              inputs=[], out_dir=tmp_path)


def test_missing_input_is_a_clear_error(tmp_path):
    missing = tmp_path / "nope.txt"
    with pytest.raises(FileNotFoundError, match="nope.txt"):
        provenance.save_figure(_figure(), "fig-x", notebook="n.ipynb", parameters={}, inputs=[missing],
                               out_dir=tmp_path, display=False)


def test_save_table_and_load_sidecars(tmp_path):
    table = pd.DataFrame({"method": ["orb", "dpvo"], "runs": [3, 4]})
    sidecar = provenance.save_table(table, "tbl-runs", notebook="n.ipynb", parameters={"g": "kitti"}, inputs=[],
                                    caption="Runs", out_dir=tmp_path)
    assert pd.read_csv(tmp_path / "tbl-runs.csv").equals(table)
    assert sidecar["outputs"]["csv"]["sha256"] == sha256_file(tmp_path / "tbl-runs.csv")
    (tmp_path / "other.json").write_text('{"not": "a sidecar"}')
    assert set(provenance.load_sidecars(tmp_path)) == {"tbl-runs"}
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(ValueError, match="broken.json"):
        provenance.load_sidecars(tmp_path)


def _papermill_notebook(path: Path) -> None:
    v4 = nbformat.v4
    nb = v4.new_notebook(cells=[
        v4.new_markdown_cell("# Provenance probe"),
        v4.new_code_cell('out_dir = "figs"\npoints = 2', metadata={"tags": ["parameters"]}),
        v4.new_code_cell("import matplotlib.pyplot as plt\nfrom analysis.core.provenance import save_figure"),
        v4.new_code_cell("fig, ax = plt.subplots()\nax.plot(range(points))\n"
                         "record = save_figure(fig, 'fig-probe', notebook='probe.ipynb', "
                         "parameters={'out_dir': out_dir, 'points': points}, inputs=[], out_dir=out_dir)"),
    ])
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, path)


def test_sidecar_cell_is_the_code_cell_ordinal_and_command_regenerates(tmp_path):
    import papermill
    source = tmp_path / "probe.ipynb"
    _papermill_notebook(source)
    executed = tmp_path / "executed" / "probe.ipynb"
    executed.parent.mkdir()
    env_before = os.environ.get(provenance.EXECUTED_NOTEBOOK_ENV)
    os.environ[provenance.EXECUTED_NOTEBOOK_ENV] = str(executed)
    try:
        papermill.execute_notebook(str(source), str(executed), parameters={"points": 4}, kernel_name="python3",
                                   cwd=str(tmp_path), progress_bar=False)
    finally:
        if env_before is None:
            os.environ.pop(provenance.EXECUTED_NOTEBOOK_ENV, None)
        else:
            os.environ[provenance.EXECUTED_NOTEBOOK_ENV] = env_before
    sidecar = json.loads((tmp_path / "figs" / "fig-probe.json").read_text())
    nb = nbformat.read(executed, as_version=4)
    code_cells = [c for c in nb.cells if c.cell_type == "code"]
    # parameters, injected-parameters, import, figure: the figure is the 4th code cell executed, and the
    # sidecar names it by its stable id in the source notebook (not by the shifted execution count)
    assert sidecar["execution_count"] == 4 == code_cells[3].execution_count
    source_cells = [c for c in nbformat.read(source, as_version=4).cells if c.cell_type == "code"]
    assert sidecar["cell"] == source_cells[2].id == code_cells[3].id
    assert sidecar["executed_notebook"] == str(executed)
    assert sidecar["parameters"] == {"out_dir": "figs", "points": 4}
    tagged = [o for o in code_cells[3].outputs if provenance.PROVENANCE_METADATA_KEY in o.get("metadata", {})]
    assert len(tagged) == 1 and "image/png" in tagged[0]["data"], "the saved figure is displayed once, tagged"
    assert not any("image/png" in o.get("data", {}) for o in code_cells[3].outputs if o not in tagged), \
        "the inline backend must not show the saved figure a second time"

    (tmp_path / "figs" / "fig-probe.json").unlink()
    # as written, from the project root, in a plain shell: no PATH to the venv, no absolute build paths
    assert sidecar["command"].startswith(".venv/bin/python -m analysis.site.run_notebook ")
    env = {k: v for k, v in os.environ.items() if k != provenance.EXECUTED_NOTEBOOK_ENV}
    env["PATH"] = "/usr/bin:/bin"
    done = subprocess.run(sidecar["command"], shell=True, cwd=provenance.PROJECT_ROOT, env=env, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    regenerated = json.loads((tmp_path / "figs" / "fig-probe.json").read_text())
    assert regenerated["parameters"] == sidecar["parameters"] and regenerated["cell"] == sidecar["cell"]


def test_sidecar_shows_as_one_line_in_a_notebook(tmp_path):
    from IPython.lib.pretty import pretty
    sidecar = provenance.save_table(pd.DataFrame({"a": [1]}), "tbl-one-line", notebook="n.ipynb", parameters={},
                                    inputs=[], out_dir=tmp_path)
    assert isinstance(sidecar, dict)
    assert pretty(sidecar) == "<table tbl-one-line saved: csv tbl-one-line.csv; provenance tbl-one-line.json>"


def test_notebook_path_is_resolved_from_the_project_root_inside_the_notebooks_folder(monkeypatch):
    from analysis.core.provenance import resolve_notebook
    from runners.config import PROJECT_ROOT

    monkeypatch.chdir(PROJECT_ROOT / "notebooks")
    assert resolve_notebook("notebooks/inputs.ipynb") == (PROJECT_ROOT / "notebooks" / "inputs.ipynb").resolve()
    assert resolve_notebook("inputs.ipynb") == (PROJECT_ROOT / "notebooks" / "inputs.ipynb").resolve()


def test_absolute_path_parameters_become_relative_to_the_kernel_folder(tmp_path):
    """Any existing folder (here one outside the project, as ../shared is): the command names it from notebooks/."""
    archive = tmp_path / "shared"
    archive.mkdir()
    command = provenance.papermill_command("notebooks/paper_numbers.ipynb", {"archive": str(archive)})
    expected = os.path.relpath(archive, provenance.PROJECT_ROOT / "notebooks")
    args = shlex.split(command)
    assert expected.startswith("../") and args[args.index("archive") + 1] == expected
    assert not any(Path(a).is_absolute() for a in args)  # no build path in the command


def test_a_parameterised_direct_run_leaves_the_report_figures_untouched(tmp_path, monkeypatch):
    """A run outside the report build with non-default parameters writes to figures/runs/<hash>/ only."""
    monkeypatch.setattr(provenance, "FIGURES_DIR", tmp_path)
    monkeypatch.delenv(provenance.EXECUTED_NOTEBOOK_ENV, raising=False)
    report = provenance.save_table(pd.DataFrame({"v": [8.2]}), "tbl-claims", notebook="notebooks/paper_numbers.ipynb",
                                   parameters={"metric": "ape_rmse", "workers": 2}, inputs=[])
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    assert Path(report["outputs"]["csv"]["path"]).parent == tmp_path  # defaults (workers aside): the report's place
    rerun = provenance.save_table(pd.DataFrame({"v": [686.0]}), "tbl-claims", notebook="notebooks/paper_numbers.ipynb",
                                  parameters={"metric": "rpe_rmse", "workers": 2}, inputs=[])
    run_dir = Path(rerun["outputs"]["csv"]["path"]).parent
    assert run_dir.parent == tmp_path / provenance.RUNS_SUBDIR and (run_dir / "tbl-claims.json").is_file()
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == before
    again = provenance.save_table(pd.DataFrame({"v": [686.0]}), "tbl-claims", notebook="notebooks/paper_numbers.ipynb",
                                  parameters={"metric": "rpe_rmse", "workers": 1}, inputs=[])
    assert Path(again["outputs"]["csv"]["path"]).parent == run_dir  # same parameters, same folder
    monkeypatch.setenv(provenance.EXECUTED_NOTEBOOK_ENV, str(tmp_path / "executed" / "paper_numbers.ipynb"))
    built = provenance.save_table(pd.DataFrame({"v": [1.0]}), "tbl-claims", notebook="notebooks/paper_numbers.ipynb",
                                  parameters={"metric": "rpe_rmse"}, inputs=[])
    assert Path(built["outputs"]["csv"]["path"]).parent == tmp_path  # the report build's own pages
