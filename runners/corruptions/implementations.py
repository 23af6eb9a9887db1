"""Which code makes a family's frames, chosen by table: the branch's function, then the branch's own family table.

``generate.BRANCH_FRAMES`` picks the per-frame function of a branch; inside it, image-space families are the
library's functions (``imagecorruptions_compat.library_function``, sped up by ``fast_paths`` where one exists),
geometry-aware families are ``geometry_aware.RENDERERS`` rows, and a compound is its two stages. :func:`resolve`
walks the same tables for one (branch, family), so a family of the table without an implementation, or a name
no table knows, is refused up front with an error naming it (``UnknownFamilyError``).
"""
from __future__ import annotations

from typing import Any, Callable

from runners.vocabulary import Branch, UnknownFamilyError, VocabularyError, family


def _compound_needs_depth(name: str) -> bool:
    from runners.corruptions.compound import parse_compound

    return bool(parse_compound(name).needs_depth)  # any "first+second", not only the table's compounds


# Branch -> whether a family of it reads depth (the family table's row for a geometry-aware family).
NEEDS_DEPTH: dict[Branch, Callable[[str], bool]] = {
    Branch.CLEAN: lambda name: False,
    Branch.IMAGE_SPACE: lambda name: False,
    Branch.GEOMETRY_AWARE: lambda name: family(Branch.GEOMETRY_AWARE, name).needs_depth,
    Branch.COMPOUND: _compound_needs_depth,
}


def needs_depth(branch: Branch, name: str) -> bool:
    """Whether generating ``name`` of ``branch`` reads metric depth."""
    return NEEDS_DEPTH[Branch(branch)](name)


def _image_space(name: str) -> Callable[..., Any]:
    from runners.corruptions.imagecorruptions_compat import library_function

    family(Branch.IMAGE_SPACE, name)  # a row of the family table, else UnknownFamilyError naming it
    return library_function(name)


def _geometry_aware(name: str) -> Callable[..., Any]:
    from runners.corruptions.geometry_aware import renderer

    family(Branch.GEOMETRY_AWARE, name)
    return renderer(name)


def _compound(name: str) -> Callable[..., Any]:
    from runners.corruptions.compound import parse_compound

    if "+" not in name:
        family(Branch.COMPOUND, name)  # refuses it, naming it
    try:
        composition = parse_compound(name)
    except ValueError as error:
        raise UnknownFamilyError(f"compound family {name!r}: {error}") from error
    for stage in (composition.first, composition.second):
        resolve(Branch.GEOMETRY_AWARE if stage.geometry_aware else Branch.IMAGE_SPACE, stage.family)
    return composition


def _clean(name: str) -> Callable[..., Any]:
    from runners.vocabulary import CLEAN_CONDITION

    if name != CLEAN_CONDITION:
        raise UnknownFamilyError(f"the clean branch has no family {name!r} (only {CLEAN_CONDITION!r})")
    return lambda image, *args, **kwargs: image


# Branch -> resolver of its family names. The real-world branch has none: its recordings are not generated.
RESOLVERS: dict[Branch, Callable[[str], Callable[..., Any]]] = {
    Branch.CLEAN: _clean,
    Branch.IMAGE_SPACE: _image_space,
    Branch.GEOMETRY_AWARE: _geometry_aware,
    Branch.COMPOUND: _compound,
}


def resolve(branch: Branch | str, name: str) -> Callable[..., Any]:
    """The implementation generating ``name`` of ``branch``; ``UnknownFamilyError`` naming it when there is none."""
    branch = Branch(branch)
    if branch not in RESOLVERS:
        raise VocabularyError(f"branch {branch.value!r} is not generated (family {name!r}): real-world conditions "
                              "are recordings")
    return RESOLVERS[branch](name)
