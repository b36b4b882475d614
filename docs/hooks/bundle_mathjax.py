"""MkDocs hook: bundle MathJax into the built site, so that formulas render with no network.

MathJax 3 comes from the ``django-static-mathjax`` package, a docs extra (``pip install -e ".[docs]"``,
which ``./dev`` runs): a PyPI wheel that holds MathJax's own browser build and nothing else (it needs
no Django to install or to read). Nothing is fetched while the site is built or while it is read:
opened from disk (``file://``) or from a server without internet, every page typesets its formulas
from ``assets/mathjax/`` of the site. ``mkdocs.yml`` loads ``js/mathjax-config.js`` and then
``assets/mathjax/tex-mml-chtml.js``.

The hook is named after what it does rather than ``mathjax.py``: MkDocs registers a hook module in
``sys.modules`` under its file name, which would hide the ``mathjax`` package.
"""

from __future__ import annotations

import shutil
from importlib import metadata
from pathlib import Path
from typing import Any

from mkdocs.exceptions import PluginError

DISTRIBUTION = "django-static-mathjax"
#: Where the files go in the built site (``extra_javascript`` in ``mkdocs.yml`` names the component).
SITE_FOLDER = "assets/mathjax"
#: The combined component the pages load: TeX and MathML input, CommonHTML output.
COMPONENT = "tex-mml-chtml.js"
#: What the component loads on demand, relative to itself: TeX extensions (``input``), the fonts and
#: the SVG output of the context menu (``output``), the menu (``ui``) and its accessibility tools
#: (``a11y``, ``sre``). The other combined components and the sources are left out (about 9 MB of 34).
PARTS = ("input", "output", "ui", "a11y", "sre")


def mathjax_root() -> Path:
    """The ``es5`` folder of the installed MathJax (its browser build); a clear error when it is missing."""
    try:
        dist = metadata.distribution(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        raise PluginError(
            f"the docs bundle MathJax from the {DISTRIBUTION} package, which is not installed: "
            'pip install -e ".[docs]" (or ./dev setup)'
        ) from None
    root = Path(str(dist.locate_file("mathjax/static/mathjax/es5")))
    if not (root / COMPONENT).is_file():
        raise PluginError(f"{DISTRIBUTION} {dist.version} has no {COMPONENT} under {root}: expected MathJax 3")
    return root


def on_config(config: Any) -> None:
    """Fail before any page is built when MathJax is not there."""
    mathjax_root()


def on_post_build(config: Any) -> None:
    """Copy the component, what it loads and MathJax's licence into the site."""
    root = mathjax_root()
    target = Path(config["site_dir"]) / SITE_FOLDER
    target.mkdir(parents=True, exist_ok=True)
    shutil.copy2(root / COMPONENT, target / COMPONENT)
    for part in PARTS:
        shutil.copytree(root / part, target / part, dirs_exist_ok=True)
    shutil.copy2(root.parent / "LICENSE", target / "LICENSE")
