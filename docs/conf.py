"""Sphinx configuration: MyST Markdown pages and the API from the docstrings (autodoc); the scene
reference is committed text, generated from the schema by _ext/scene_reference.py.

Build: ``pip install -e '.[docs]' && python -m sphinx -W -b html docs docs/_build/html``.
"""

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # the checkout's granular, also when it is not installed
sys.path.insert(0, str(HERE / "_ext"))

from granular import __version__  # noqa: E402

project = "granular"
author = "the granular authors"
release = version = __version__

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.mathjax"]
napoleon_google_docstring = True  # the Args: / Returns: sections of the docstrings
napoleon_numpy_docstring = False
source_suffix = {".md": "markdown"}
myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 3
exclude_patterns = ["_build", "_ext", "examples", "README.md"]
# index.md ends its toctree with a glob for pages added later; it may match none
suppress_warnings = ["toc.empty_glob"]

autodoc_member_order = "bysource"
autodoc_default_options = {"show-inheritance": True}
autodoc_typehints = "signature"

html_theme = "alabaster"
html_title = f"granular {version}"

# Maths without a network: a MathJax 2 installed on this machine (Debian: apt-get install
# libjs-mathjax; or GRANULAR_MATHJAX=/path/to/mathjax) is copied into the build and used instead
# of the CDN's.
import os  # noqa: E402

for _local in (os.environ.get("GRANULAR_MATHJAX"), "/usr/share/javascript/mathjax"):
    if _local and (Path(_local) / "MathJax.js").is_file():
        html_static_path = [_local]  # its files land in _static/
        mathjax_path = "MathJax.js?config=TeX-AMS-MML_HTMLorMML"
        break
