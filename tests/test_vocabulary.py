"""The one vocabulary (runners/vocabulary.py) and dispatch by table: every family of the table resolves to the
code that generates it, an unknown family is refused with a project error naming it, the family lists of the
branches' modules are the table's, and the vocabulary sits at the ground floor."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest
from synthetic_sequence import write_synthetic_sequence

from analysis.archive import archive_layout
from runners.corruptions import compound, geometry_aware, geometry_params, implementations, registry
from runners.corruptions.generate import BRANCH_FRAMES, generate_variant
from runners.corruptions.imagecorruptions_compat import LIBRARY_FAMILIES
from runners.corruptions.implementations import NEEDS_DEPTH
from runners.errors import ProjectError
from runners.sequence_io import load_sequence
from runners.vocabulary import (
    CLEAN_CONDITION,
    CLEAN_CORRUPTION,
    FAMILIES,
    SEVERITIES,
    Branch,
    SeverityError,
    UnknownFamilyError,
    VocabularyError,
    check_severity,
    default_branch,
    family,
    family_names,
)

ROOT = Path(__file__).resolve().parents[1]


def test_the_vocabulary_imports_nothing_of_the_project_but_the_errors():
    tree = ast.parse((ROOT / "runners" / "vocabulary.py").read_text(encoding="utf-8"))
    modules = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    modules |= {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    assert {m for m in modules if m and m.split(".")[0] in ("runners", "analysis")} == {"runners.errors"}


@pytest.mark.parametrize("row", FAMILIES, ids=[row.key for row in FAMILIES])
def test_every_family_of_the_table_resolves_to_its_implementation(row):
    assert callable(implementations.resolve(row.branch, row.name))
    assert row.branch in BRANCH_FRAMES  # generation has a per-frame function for its branch


def test_every_generated_branch_has_a_frame_function_and_a_resolver():
    generated = {row.branch for row in FAMILIES} | {Branch.CLEAN}
    assert generated <= set(BRANCH_FRAMES) and generated <= set(implementations.RESOLVERS) <= set(NEEDS_DEPTH)
    with pytest.raises(VocabularyError, match="not generated"):
        implementations.resolve(Branch.REAL, "rainy")


@pytest.mark.parametrize("branch", [Branch.IMAGE_SPACE, Branch.GEOMETRY_AWARE, Branch.COMPOUND, Branch.CLEAN])
def test_an_unknown_family_is_refused_naming_it(branch):
    with pytest.raises(UnknownFamilyError, match="haze") as caught:
        implementations.resolve(branch, "haze")
    assert isinstance(caught.value, ProjectError)


def test_a_table_row_without_an_implementation_is_refused(monkeypatch):
    monkeypatch.delitem(geometry_aware.RENDERERS, geometry_params.GeometryFamily.RAIN)
    with pytest.raises(UnknownFamilyError, match="'rain'"):
        implementations.resolve(Branch.GEOMETRY_AWARE, "rain")
    with pytest.raises(UnknownFamilyError, match="'rain'"):  # and so is the compound that uses it
        implementations.resolve(Branch.COMPOUND, "rain+contrast")


def test_generation_refuses_an_unknown_family_naming_it(tmp_path):
    seq = load_sequence(write_synthetic_sequence(tmp_path / "k", "kitti", n_frames=2, width=32, height=24))
    with pytest.raises(UnknownFamilyError, match="haze"):
        generate_variant(seq, "haze", 3, tmp_path / "out", branch="geometry_aware", progress=False)
    with pytest.raises(UnknownFamilyError, match="haze"):
        generate_variant(seq, "haze+contrast", 3, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()  # refused before anything is written


def test_the_branch_modules_lists_are_the_tables():
    assert [f.value for f in registry.Family] == list(family_names(Branch.IMAGE_SPACE)) == sorted(
        LIBRARY_FAMILIES, key=list(family_names(Branch.IMAGE_SPACE)).index)
    # the order seeds each geometry-aware family's RNG stream (geometry_aware._rng): it must not change
    assert [f.value for f in geometry_params.GeometryFamily] == [
        "far_focus", "near_focus", "flash", "fog", "iso_noise", "low_light", "rain"]
    assert [f.value for f in compound.CompoundFamily] == list(family_names(Branch.COMPOUND))
    assert compound.ARCHIVE_NAMES[compound.CompoundFamily.FOG_CONTRAST] == "mix_fog_contrast"
    assert archive_layout.IMAGE_SPACE_FAMILIES == tuple(f.value for f in registry.PAPER_IMAGE_SPACE)
    assert len(registry.PAPER_IMAGE_SPACE) == 13 and len(archive_layout.GEOMETRY_AWARE_FAMILIES) == 7
    assert archive_layout.COMPOUND_FAMILIES == registry.PAPER_COMPOUND and len(registry.PAPER_COMPOUND) == 3
    assert {f.name for f in FAMILIES if f.branch is Branch.IMAGE_SPACE and f.stochastic} == {
        f.value for f in registry.STOCHASTIC}
    for row in FAMILIES:
        if row.branch is Branch.GEOMETRY_AWARE:
            assert geometry_params.GeometryFamily(row.name).needs_depth is row.needs_depth
        if row.branch is Branch.COMPOUND:
            assert compound.parse_compound(row.name).needs_depth is row.needs_depth
    assert archive_layout.GROUP_BRANCH[archive_layout.Group.FOURSEASONS] is Branch.REAL
    assert archive_layout.Branch is Branch  # the archive's branch is the vocabulary's, not a copy


def test_one_name_two_branches_and_the_legacy_default():
    assert family(Branch.IMAGE_SPACE, "fog").in_paper is False and family(Branch.GEOMETRY_AWARE, "fog").in_paper
    assert default_branch("fog") is Branch.GEOMETRY_AWARE  # the paper's fog, for keys without a branch
    assert default_branch("glass_blur") is Branch.IMAGE_SPACE and default_branch("snow+contrast") is Branch.COMPOUND
    assert default_branch(CLEAN_CORRUPTION) is Branch.CLEAN and CLEAN_CONDITION == Branch.CLEAN.value
    with pytest.raises(UnknownFamilyError, match="haze"):
        default_branch("haze")


@pytest.mark.parametrize("bad", [0, 6, 2.5, "3", True, None])
def test_one_severity_check(bad):
    assert [check_severity(s) for s in SEVERITIES] == [1, 2, 3, 4, 5]
    with pytest.raises(SeverityError, match="severity must be an integer in 1..5"):
        check_severity(bad)
    with pytest.raises(SeverityError):  # every branch's entry point uses the same check
        geometry_params.parameters_for("fog", bad)
