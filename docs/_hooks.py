"""mkdocs hook: the docstrings name other objects with Sphinx roles (``:class:`jaxcal.X```),
which Markdown renders as the role's text before the code. Keep the code, drop the role."""

import re

_ROLE = re.compile(r":(?:class|func|meth|attr|mod|data|obj|exc):(?=<code>)")


def on_page_content(html, **kwargs):
    return _ROLE.sub("", html)
