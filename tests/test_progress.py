"""Progress of long notebook work reaches the terminal of whoever runs the page, never the page itself."""
from __future__ import annotations

import io

import nbformat

from runners.config import PROJECT_ROOT


def test_progress_bar_inside_a_kernel_reaches_the_terminal_not_the_page(tmp_path, capfd):
    import papermill

    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell("from runners.progress import tqdm\n"
                                          "for _ in tqdm(range(5), desc='corrupting', unit='variant'):\n    pass\n"
                                          "print('5 variants done')")]
    nbformat.write(nb, tmp_path / "p.ipynb")
    page_stderr = io.StringIO()
    out = papermill.execute_notebook(str(tmp_path / "p.ipynb"), str(tmp_path / "o.ipynb"), kernel_name="python3",
                                     progress_bar=False, stderr_file=page_stderr, cwd=str(PROJECT_ROOT))
    _, terminal = capfd.readouterr()  # the kernel is a subprocess: its own stderr is fd-level output
    assert "corrupting" in terminal and "5/5" in terminal
    assert "corrupting" not in page_stderr.getvalue()
    outputs = out.cells[0].outputs
    assert [(o.output_type, o.get("name")) for o in outputs] == [("stream", "stdout")]
    assert outputs[0].text == "5 variants done\n"


def test_progress_outside_a_kernel_is_plain_stderr(capsys):
    from runners.progress import progress_stream, tqdm

    for _ in tqdm(range(3), desc="plain"):
        pass
    assert "plain" in capsys.readouterr().err
    assert progress_stream() is __import__("sys").stderr


def test_long_work_uses_the_text_bars():
    import analysis.archive.archive_source
    import analysis.archive.audit
    import analysis.archive.reevaluation
    import analysis.core.evaluate
    import analysis.live.depth_accuracy
    import runners.live_study
    import runners.progress
    import runners.sweep
    import runners.synthetic_scene

    for module in (runners.live_study, runners.sweep, analysis.core.evaluate, analysis.archive.archive_source,
                   analysis.archive.audit, analysis.archive.reevaluation, analysis.live.depth_accuracy,
                   runners.synthetic_scene):
        assert module.tqdm is runners.progress.tqdm


def test_report_build_streams_the_pages_stderr():
    import inspect

    from analysis import report_build

    assert "stderr_file=sys.stderr" in inspect.getsource(report_build.execute_page)
