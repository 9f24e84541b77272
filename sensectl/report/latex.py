"""The report's tables as LaTeX: ``booktabs`` tables with ``siunitx`` numbers and units.

:func:`export` walks the report's blocks and writes every :class:`~sensectl.report.render.Table`
that has a ``name`` as one ``table`` (or, when too wide for a column, ``table*``) float, titled by
the heading above it. A table without a LaTeX layout of its own is converted cell by cell by
:func:`text`: the numbers of the Markdown report (already rounded: the same digits) become
``\\num{...}``, LaTeX's special characters are escaped, and the symbols the report writes in
Unicode (λ, θ, ⁻¹, q̂, −, ≤, ...) become math. The output is ASCII, so pdflatex, lualatex and
xelatex all take it.

In a paper: ``\\usepackage{booktabs}`` and ``\\usepackage{siunitx}`` in the preamble, then
``\\input{tables/table1.tex}``. ``tables/tables.tex`` is a two-column document that inputs every
table (``pdflatex tables.tex`` shows them at a paper's width).
"""

from __future__ import annotations

import re
import unicodedata
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from sensectl.report.blocks import Block, Heading, Table, TexTable

__all__ = ["TexFile", "export", "preview_document", "stacked", "text", "to_latex"]

#: Packages the tables need (``booktabs``: the rules; ``siunitx``: ``\num``, ``\si``).
PACKAGES: tuple[str, ...] = ("booktabs", "siunitx")
#: A column of a two-column paper and the text width [in] (IEEE: 3.5 in, 7.16 in).
COLUMN_WIDTH, TEXT_WIDTH = 3.4, 7.0
#: Estimated width of one character of \small text [in].
_CHAR_IN = 0.066
#: A header breaks over lines when longer than its column's widest cell or this many characters.
_HEADER_MIN = 10
_PT = 1.0 / 72.27
#: Font size commands with their scale and \tabcolsep [pt], tried in order until the estimated
#: width fits (the last one is kept).
_SIZES: tuple[tuple[str, float, float], ...] = (("small", 1.0, 4.0), ("footnotesize", 0.89, 3.5),
                                                ("scriptsize", 0.78, 3.0))

# --- text to LaTeX ---------------------------------------------------------------------------

_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#",
            "_": r"\_", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}",
            "^": r"\textasciicircum{}"}
#: Characters written in math mode.
_MATH = {"λ": r"\lambda", "θ": r"\theta", "μ": r"\mu", "χ": r"\chi", "σ": r"\sigma",
         "Δ": r"\Delta", "δ": r"\delta", "γ": r"\gamma", "π": r"\pi", "α": r"\alpha",
         "β": r"\beta", "ε": r"\varepsilon", "ω": r"\omega", "ρ": r"\rho", "τ": r"\tau",
         "η": r"\eta", "ξ": r"\xi", "ν": r"\nu", "φ": r"\varphi", "κ": r"\kappa",
         "Σ": r"\Sigma", "Γ": r"\Gamma", "Ω": r"\Omega",
         "−": "-", "×": r"\times", "≤": r"\leq", "≥": r"\geq", "≈": r"\approx",
         "±": r"\pm", "∓": r"\mp", "·": r"\cdot", "→": r"\to", "‖": r"\|", "∞": r"\infty",
         "∈": r"\in", "≠": r"\neq", "<": "<", ">": ">", "|": "|", "Ē": r"\bar{E}",
         "ẑ": r"\hat{z}"}
#: Words of the report written as one symbol.
_MATH_WORDS = {"λmin": r"\lambda_{\min}", "λmax": r"\lambda_{\max}"}
#: Characters written in text mode.
_TEXT = {"–": "--", "—": "---", "‘": "`", "’": "'", "“": "``", "”": "''", "…": r"\ldots{}",
         "½": "1/2", "°": r"\si{\degree}", "\u00a0": "~", "\u2009": r"\,", "\u202f": r"\,"}
_SUPERSCRIPT = dict(zip("⁰¹²³⁴⁵⁶⁷⁸⁹⁻⁺ⁿ", "0123456789-+n", strict=True))
_SUBSCRIPT = dict(zip("₀₁₂₃₄₅₆₇₈₉₋₊", "0123456789-+", strict=True))
_COMBINING = {"\u0302": r"\hat", "\u0304": r"\bar", "\u0303": r"\tilde", "\u0307": r"\dot"}
#: A number as :func:`sensectl.report.render.num` writes it, not part of a word.
_NUMBER = re.compile(r"(?<![\w.])[-−]?\d+(?:\.\d+)?(?:e[-+]?\d+)?(?![\w.])")
#: A one-letter symbol with a one-character subscript, as the report writes them (t_f, e_x).
_SUBSCRIPTED = re.compile(r"(?<!\w)([A-Za-z])_([A-Za-z0-9])(?!\w)")


def _tokens(s: str) -> list[tuple[bool, str]]:
    """``s`` as (math?, LaTeX) pieces, numbers as ``\\num{}`` (text), unicode mapped."""
    out: list[tuple[bool, str]] = []
    i = 0
    while i < len(s):
        match = _NUMBER.match(s, i)
        if match:
            out.append((False, r"\num{" + match.group().replace("−", "-") + "}"))
            i = match.end()
            continue
        word = next((w for w in _MATH_WORDS if s.startswith(w, i)), None)
        if word is not None:
            out.append((True, _MATH_WORDS[word]))
            i += len(word)
            continue
        symbol = _SUBSCRIPTED.match(s, i)
        if symbol:
            out.append((True, f"{symbol.group(1)}_{{{symbol.group(2)}}}"))
            i = symbol.end()
            continue
        c = s[i]
        nxt = s[i + 1] if i + 1 < len(s) else ""
        if nxt in _COMBINING:
            base = _MATH.get(c, c if c.isalnum() else _SPECIAL.get(c, c))
            out.append((True, f"{_COMBINING[nxt]}{{{base}}}"))
            i += 2
            continue
        if (c.isascii() and c.isalpha() and (nxt in _SUPERSCRIPT or nxt in _SUBSCRIPT)
                and (i == 0 or not s[i - 1].isalnum())):
            out.append((True, c))  # a symbol with an index: P⁻¹ is $P^{-1}$
            i += 1
            continue
        for table, mark in ((_SUPERSCRIPT, "^"), (_SUBSCRIPT, "_")):
            if c in table:
                j = i
                while j < len(s) and s[j] in table:
                    j += 1
                out.append((True, f"{mark}{{{''.join(table[ch] for ch in s[i:j])}}}"))
                i = j
                break
        else:
            if c in _MATH:
                out.append((True, _MATH[c]))
            elif c in _TEXT:
                out.append((False, _TEXT[c]))
            elif c in _SPECIAL:
                out.append((False, _SPECIAL[c]))
            else:
                out.append((False, unicodedata.normalize("NFC", c)))
            i += 1
    return out


def text(s: str) -> str:
    """A text cell or header as LaTeX (numbers ``\\num{}``, specials escaped, symbols math).

    >>> print(text("λmin(P⁻¹) [25 %, 75 %] of og_v at t_f: −0.5"))
    $\\lambda_{\\min}$(P$^{-1}$) [\\num{25} \\%, \\num{75} \\%] of og\\_v at $t_{f}$: \\num{-0.5}
    """
    pieces: list[str] = []
    math: list[str] = []
    for is_math, piece in _tokens(s):
        if is_math:
            math.append(piece)
            continue
        if math:
            pieces.append("$" + " ".join(math).replace(" ^", "^").replace(" _", "_") + "$")
            math = []
        pieces.append(piece)
    if math:
        pieces.append("$" + " ".join(math).replace(" ^", "^").replace(" _", "_") + "$")
    return "".join(pieces)


# --- tables ----------------------------------------------------------------------------------


def _visible_length(cell: str) -> int:
    """Rough printed length in characters of a LaTeX cell (commands and braces dropped; of a
    stacked cell, :func:`stacked`, its longest line)."""
    if "\\\\" in cell:
        inner = re.sub(r"\\(begin|end)\{tabular\}(\[t\])?(\{@\{\}[lrc]@\{\}\})?", "", cell)
        return max(_visible_length(line) for line in inner.split("\\\\"))
    # siunitx groups long digit runs in threes with a thin space: count half a character each;
    # it writes 1e-05 as 1 x 10^-5: three characters more
    groups = sum(len(d) // 3 for d in re.findall(r"\d{5,}", cell))
    groups += 6 * len(re.findall(r"\\num\{[^}]*e[-+]?\d+\}", cell))
    stripped = re.sub(r"\\(num|si|mathrm|hat|bar|textit|textbf)\b", "", cell)
    stripped = re.sub(r"\\(min|max|lambda|theta)\b", "xx", stripped)
    stripped = re.sub(r"\\[a-zA-Z]+", "x", stripped)
    return len(re.sub(r"[{}$^_]", "", stripped)) + (groups + 1) // 2


def stacked(lines: Sequence[str], align: str = "r") -> str:
    """Several lines in one cell (a nested tabular, top-aligned with the row; ``align``: l, r or
    c)."""
    # "{}" after each line break: a next line starting with "[" is not \\'s optional argument
    return (f"\\begin{{tabular}}[t]{{@{{}}{align}@{{}}}}" + " \\\\{} ".join(lines)
            + "\\end{tabular}")


def _estimated_width(header: Sequence[str], rows: Sequence[Sequence[str]],
                     groups: Sequence[tuple[str, int]], scale: float, sep_pt: float) -> float:
    """Width [in] of the table: the longest cell of each column (a header group widens the
    last column it spans when it is longer than they are), plus the columns' padding."""
    pad = sep_pt * _PT
    cols = len(header)
    chars = [max([_visible_length(header[j]), *(_visible_length(r[j]) for r in rows)])
             for j in range(cols)]
    widths = [c * _CHAR_IN * scale + 2 * pad for c in chars]
    col = 0
    for label, span in groups:
        need = _visible_length(label) * _CHAR_IN * scale + 2 * pad
        have = sum(widths[col:col + span])
        if label and need > have:
            widths[col + span - 1] += need - have
        col += span
    return sum(widths) - 2 * pad  # @{} at both ends


def _protect(cells: Sequence[str]) -> list[str]:
    """A row's cells, the first one guarded so that "[" is not the previous ``\\\\``'s
    optional argument."""
    out = list(cells)
    if out and out[0].startswith("["):
        out[0] = "{}" + out[0]
    return out


@dataclass(frozen=True)
class TexFile:
    """One exported table: its file stem and its LaTeX."""

    name: str
    source: str


def _wrap(cell: str, chars: int, align: str) -> str:
    """A header cell longer than ``chars`` printed characters, broken at spaces outside math
    into lines of at most about ``chars`` (a :func:`stacked` cell); shorter ones unchanged."""
    if _visible_length(cell) <= chars or "\\\\" in cell:
        return cell
    words, depth, math, start = [], 0, False, 0
    for i, ch in enumerate(cell):  # break at spaces outside math, brackets and parentheses
        if ch == "$":
            math = not math
        elif ch in "[(" and not math:
            depth += 1
        elif ch in "])" and not math:
            depth = max(0, depth - 1)
        elif ch == " " and depth == 0 and not math:
            words.append(cell[start:i])
            start = i + 1
    words = [w for w in (*words, cell[start:]) if w]
    lines: list[str] = []
    for word in words:
        if lines and _visible_length(lines[-1] + " " + word) <= chars:
            lines[-1] += " " + word
        else:
            lines.append(word)
    return stacked(lines, align) if len(lines) > 1 else cell


def to_latex(table: Table, title: str, context: str = "") -> str:
    """One table as a ``table``/``table*`` float with caption and label.

    The caption is ``title`` (the heading above the table), ``context`` (e.g. the grid point)
    and the table's note. Columns: the first left-aligned, the others right-aligned; a header
    much longer than its column's cells breaks over lines; a row of one cell is a label across
    the whole table. Its type size is the largest of \\small, \\footnotesize, \\scriptsize at
    which its estimated width fits a column (``table``) or else the page (``table*``).
    """
    tex = table.tex or TexTable(header=tuple(text(h) for h in table.header))
    rows = tex.rows if tex.rows is not None else tuple(tuple(text(c) for c in r)
                                                        for r in table.rows)
    n = len(tex.header)
    if any(len(r) not in (1, n) for r in rows):
        raise ValueError(f"table {table.name!r}: rows differ in length from its header")
    if tex.groups and sum(span for _, span in tex.groups) != n:
        raise ValueError(f"table {table.name!r}: header groups do not span its {n} columns")
    body = [r for r in rows if len(r) == n]
    widest = [max([_HEADER_MIN, *(_visible_length(r[j]) for r in body)]) for j in range(n)]
    header = tuple(_wrap(h, widest[j], "l" if j == 0 else "r")
                   for j, h in enumerate(tex.header))
    wide = _estimated_width(header, body, tex.groups, *_SIZES[0][1:]) > COLUMN_WIDTH
    size, _, sep = _SIZES[-1]
    for name, scale, sep_pt in _SIZES:
        if _estimated_width(header, body, tex.groups, scale, sep_pt) <= (
                TEXT_WIDTH if wide else COLUMN_WIDTH):
            size, sep = name, sep_pt
            break
    if tex.note is not None:
        note = tex.note
    else:
        note = text(table.caption)
        note = note[:1].upper() + note[1:]
    head = tex.title if tex.title is not None else text(title)
    caption = head + (f" ({text(context)})" if context else "") + "."
    if note:
        caption += " " + note + ("" if note.endswith(".") else ".")
    env = "table*" if wide else "table"
    label = "tab:sensectl-" + re.sub(r"[^A-Za-z0-9]+", "-", table.name).strip("-")
    lines = [
        f"% {table.name}: written by sensectl report; needs \\usepackage{{booktabs}} and "
        "\\usepackage{siunitx}.",
        f"\\begin{{{env}}}[tbp]",
        "\\centering",
        f"\\{size}",
        f"\\setlength{{\\tabcolsep}}{{{sep:g}pt}}",
        f"\\caption{{{caption}}}",
        f"\\label{{{label}}}",
        "\\begin{tabular}{@{}l" + "r" * (n - 1) + "@{}}",
        "\\toprule",
    ]
    if tex.groups:
        cells, rules, col = [], [], 1
        for label_text, span in tex.groups:
            if label_text:
                cells.append(f"\\multicolumn{{{span}}}{{c}}{{{label_text}}}")
                rules.append(f"\\cmidrule(lr){{{col}-{col + span - 1}}}")
            else:
                cells.extend([""] * span)
            col += span
        lines.append(" & ".join(cells) + " \\\\")
        if rules:
            lines.append(" ".join(rules))
    lines.append(" & ".join(_protect(header)) + " \\\\")
    lines.append("\\midrule")
    for i, row in enumerate(rows):
        if i in tex.rules and i > 0:
            lines.append("\\midrule")
        if len(row) == 1 and n > 1:
            lines.append(f"\\multicolumn{{{n}}}{{@{{}}l}}{{{row[0]}}} \\\\")
        else:
            lines.append(" & ".join(_protect(row)) + " \\\\")
    lines += ["\\bottomrule", "\\end{tabular}", f"\\end{{{env}}}", ""]
    return "\n".join(lines)


def export(blocks: Iterable[Block]) -> list[TexFile]:
    """Every named table of the document, titled by the heading above it.

    A table below a level-2 heading other than "Results" (a grid point's section) carries that
    heading in its caption too.

    Raises
    ------
    ValueError
        When two tables have the same name.
    """
    files: list[TexFile] = []
    section, title = "", ""
    for block in blocks:
        if isinstance(block, Heading):
            if block.level <= 2:
                section = "" if block.text == "Results" else block.text
            title = block.text
        elif isinstance(block, Table) and block.name:
            context = section if section != title else ""
            files.append(TexFile(block.name, to_latex(block, title, context)))
    names = [f.name for f in files]
    if len(set(names)) != len(names):
        raise ValueError(f"tables share a name: {sorted(n for n in names if names.count(n) > 1)}")
    return files


def preview_document(names: Sequence[str], title: str) -> str:
    """A two-column article (7 in of text, like IEEE's) that inputs ``<name>.tex`` for each name,
    one float page after another (``\\clearpage``: LaTeX holds at most 18 floats)."""
    body = "\n".join(f"\\input{{{name}.tex}}\n\\clearpage" for name in names)
    return (
        "% Every table of the report at a paper's width: pdflatex tables.tex\n"
        "\\documentclass[twocolumn,10pt]{article}\n"
        "\\usepackage[letterpaper,margin=0.75in]{geometry}\n"
        "\\usepackage{" + ",".join(PACKAGES) + "}\n"
        "\\begin{document}\n"
        f"\\section*{{{text(title)}}}\n"
        "Every table of the report, one float page each. In a paper: "
        "\\verb|\\usepackage{booktabs,siunitx}| and \\verb|\\input{NAME.tex}|.\n"
        f"{body}\n"
        "\\end{document}\n"
    )
