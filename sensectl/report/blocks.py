"""The report's document model: a flat list of blocks (headings, paragraphs, tables, images).

:mod:`sensectl.report.render` builds the blocks and writes them as Markdown and HTML;
:mod:`sensectl.report.latex` writes the named tables as LaTeX. A new table of the report is a
:class:`Table` of text cells (numbers formatted once, by ``render.num``) with a ``name`` if it
belongs in ``tables/``; a :class:`TexTable` gives it a LaTeX layout of its own where the generic
conversion is not enough (units in the header, grouped columns).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Block", "Heading", "Image", "Paragraph", "Table", "TexTable"]



@dataclass(frozen=True)
class Heading:
    """A heading; level 1 is the title, 2 a section (a grid point), 3 a table's or figure's."""

    text: str
    level: int = 2


@dataclass(frozen=True)
class Paragraph:
    """A paragraph of plain text (escaped by each renderer)."""

    text: str


@dataclass(frozen=True)
class TexTable:
    """A table's LaTeX layout where the generic conversion of its text is not enough.

    ``header``: LaTeX header cells (SI units through siunitx); ``rows``: LaTeX cells, or None
    for the table's text rows converted (:func:`sensectl.report.latex.text`); ``groups``: an
    optional header row above, (LaTeX text, columns spanned) with a rule under each non-empty
    one; ``rules``: row indices before which a ``\\midrule`` goes; ``title``: the caption's
    first sentence (LaTeX; None: the heading above the table, converted); ``note``: the
    caption's text after it (LaTeX; None: the table's caption converted).
    """

    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...] | None = None
    groups: tuple[tuple[str, int], ...] = ()
    rules: tuple[int, ...] = ()
    title: str | None = None
    note: str | None = None


@dataclass(frozen=True)
class Table:
    """A table: header and rows of text cells (the numbers already formatted), a caption.

    A table with a ``name`` is also written as ``tables/<name>.tex`` (:mod:`sensectl.report.latex`
    converts its text, or uses its own ``tex`` layout), titled by the heading above it.
    """

    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    caption: str = ""
    name: str = ""
    tex: TexTable | None = None


@dataclass(frozen=True)
class Image:
    """A figure: the file shown (relative to the report folder), its caption, its other files
    (other formats and widths, the data as CSV), linked beside it."""

    path: str
    caption: str
    files: tuple[str, ...] = ()


Block = Heading | Paragraph | Table | Image
