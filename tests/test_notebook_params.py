"""One parameter check for every notebook: unknown names, wrong types and disallowed values fail at once."""
from __future__ import annotations

from pathlib import Path

import nbformat
import papermill as pm
import pytest

from analysis.core.notebook_params import NotebookParameterError, check_parameters, check_values, declared_parameters
from runners.errors import ProjectError

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
AUDIT = "notebooks/paper_audit.ipynb"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_every_notebook_declares_typed_parameters_and_checks_them_first(path: Path):
    specs = declared_parameters(path)
    assert specs and all(spec.types for spec in specs.values())
    check_values(path, {name: spec.default for name, spec in specs.items()})  # its own defaults pass
    code = [c for c in nbformat.read(path, as_version=4).cells if c.cell_type == "code"]
    first_lines = code[1].source.splitlines()[:3]  # before anything else of the page runs
    assert any(f'check_parameters("{path.name}", globals())' in line for line in first_lines)


@pytest.mark.parametrize("values, expected", [
    ({"metric": "n_est"}, "metric accepts one of 'ape_rmse', 'rpe_rmse'"),
    ({"alignment": "foo"}, "alignment accepts one of 'sim3', 'se3', 'origin', 'none'"),
    ({"max_dif": 0.05}, "unknown parameter(s) ['max_dif']"),
    ({"workers": "2"}, "workers='2' is a str; workers accepts int"),
    ({"workers": True}, "workers accepts int"),
    ({"max_diff": -1.0}, "max_diff=-1.0 is not accepted"),
    ({"rpe_delta": 1.5}, "whole number"),
    ({"sensitivity_alignments": ["sim3", "foo"]}, "each element must be one of 'sim3'"),
])
def test_bad_values_name_the_parameter_and_what_it_accepts(values, expected):
    with pytest.raises(NotebookParameterError) as info:
        check_values(AUDIT, values)
    assert expected in str(info.value) and isinstance(info.value, ProjectError)


def test_good_values_pass_and_ints_are_floats():
    check_values(AUDIT, {"max_diff": 0.05, "alignment": "se3", "rpe_delta": 100, "rpe_unit": "metres", "workers": 1})


def test_kernel_namespace_check_sees_injected_unknowns():
    namespace = {"archive": "", "metric": "ape_rmse", "typo_param": 3, "In": [], "_": None, "print": print}
    with pytest.raises(NotebookParameterError, match="typo_param"):
        check_parameters(AUDIT, namespace)
    assert check_parameters(AUDIT, {"archive": "", "In": []}) == {"archive": ""}


@pytest.mark.parametrize("parameters, expected", [({"alignment": "foo"}, "alignment accepts one of"),
                                                  ({"max_dif": 0.05}, "unknown parameter")])
def test_a_direct_papermill_run_fails_at_the_check(tmp_path, parameters, expected):
    with pytest.raises(pm.PapermillExecutionError) as info:
        pm.execute_notebook(str(NOTEBOOKS[0].parent / "paper_numbers.ipynb"), str(tmp_path / "out.ipynb"),
                            parameters=parameters, kernel_name="python3", progress_bar=False,
                            cwd=str(NOTEBOOKS[0].parent))
    assert info.value.ename == "NotebookParameterError" and expected in info.value.evalue
    assert info.value.exec_count == 3  # the cell right after the parameters and papermill's injected cell
