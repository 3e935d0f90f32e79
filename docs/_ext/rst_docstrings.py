"""A griffe extension for the API site: the docstrings' reStructuredText bits as Markdown.

The package's docstrings are Google style with two reStructuredText habits that read well in
``help()``: ``.. math::`` blocks and ``:func:`name``` roles. MkDocs renders Markdown, so this
rewrites them when mkdocstrings loads the package (the source is untouched): a math block
becomes ``$$ … $$`` (rendered by ``pymdownx.arithmatex``), a role becomes inline code, and an
``Example:`` section is read as griffe's ``Examples:`` (its ``>>>`` lines rendered as code, not
as Markdown text).
"""

from __future__ import annotations

import re

import griffe

_ROLE = re.compile(r":(?:func|class|meth|attr|mod|data|obj|exc):`~?([^`]+)`")
_EXAMPLE = re.compile(r"^([ \t]*)Example:[ \t]*$", re.M)
_MATH = re.compile(r"^(?P<indent>[ \t]*)\.\. math::[ \t]*(?P<first>.*)$")


def rst_to_markdown(text: str) -> str:
    r"""Rewrite ``.. math::`` blocks as ``$$`` blocks and Sphinx roles as inline code.

    >>> rst_to_markdown("Example:\n    >>> 1")
    'Examples:\n    >>> 1'
    >>> print(rst_to_markdown("See :func:`rollout_weights`.\n\n.. math:: a = b\n          + c\n\nEnd."))
    See `rollout_weights`.
    <BLANKLINE>
    $$
    a = b
    + c
    $$
    <BLANKLINE>
    End.
    """
    lines, out, i = text.splitlines(), [], 0
    while i < len(lines):
        match = _MATH.match(lines[i])
        if not match:
            out.append(lines[i])
            i += 1
            continue
        indent, body = match["indent"], [match["first"].strip()] if match["first"].strip() else []
        i += 1
        # the block: a blank line before its first line, then every line indented deeper
        while i < len(lines):
            line = lines[i]
            deeper = len(line) - len(line.lstrip()) > len(indent)
            if line.strip() and deeper:
                body.append(line.strip())
            elif line.strip() or body:
                break
            i += 1
        out += [f"{indent}$$", *(f"{indent}{b}" for b in body), f"{indent}$$"]
    return _EXAMPLE.sub(r"\1Examples:", _ROLE.sub(r"`\1`", "\n".join(out)))


class RstDocstrings(griffe.Extension):
    """Apply :func:`rst_to_markdown` to every docstring mkdocstrings loads."""

    def on_instance(self, *, obj: griffe.Object, **kwargs) -> None:  # noqa: D102
        if obj.docstring is not None:
            obj.docstring.value = rst_to_markdown(obj.docstring.value)
