"""Progress of long notebook work reaches the terminal while the page runs (papermill's stderr stream)."""
from __future__ import annotations

import io

import nbformat

from runners.config import PROJECT_ROOT


def test_progress_bar_inside_a_kernel_is_a_live_stderr_stream(tmp_path):
    import papermill

    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell("from runners.progress import tqdm\n"
                                          "for _ in tqdm(range(5), desc='corrupting', unit='variant'):\n    pass")]
    nbformat.write(nb, tmp_path / "p.ipynb")
    live = io.StringIO()
    out = papermill.execute_notebook(str(tmp_path / "p.ipynb"), str(tmp_path / "o.ipynb"), kernel_name="python3",
                                     progress_bar=False, stderr_file=live, cwd=str(PROJECT_ROOT))
    assert "corrupting" in live.getvalue() and "5/5" in live.getvalue()
    assert {o.output_type for o in out.cells[0].outputs} == {"stream"}  # text, not a widget


def test_long_work_uses_the_text_bars():
    import analysis.core.evaluate
    import runners.live_study
    import runners.progress
    import runners.sweep

    for module in (runners.live_study, runners.sweep, analysis.core.evaluate):
        assert module.tqdm is runners.progress.tqdm


def test_report_build_streams_the_pages_stderr():
    import inspect

    from analysis import report_build

    assert "stderr_file=sys.stderr" in inspect.getsource(report_build.execute_page)
