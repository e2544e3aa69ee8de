"""Sphinx configuration of the API reference (built by the test command: warnings are errors, nitpicky)."""

project = "iwip-fmu"
author = "iwip-fmu developers"
extensions = ["sphinx.ext.autodoc", "sphinx.ext.autosummary"]
autosummary_generate = True
autodoc_default_options = {
    "members": True,
    "undoc-members": False,
    "show-inheritance": True,
    "ignore-module-all": True,  # a package documents what it defines; re-exports are documented where defined
}
autodoc_typehints = "none"
nitpicky = True
root_doc = "index"
exclude_patterns = ["_build"]
html_theme = "alabaster"

# Names from the standard library and third-party packages: no inventory is fetched (nothing is
# downloaded at build time), so references to them are not checked.
nitpick_ignore_regex = [
    (
        "py:.*",
        r"(pathlib|enum|collections|typing|os|sys|subprocess|threading|socket|random|ctypes|sysconfig|zipfile)(\..*)?",
    ),
    (
        "py:.*",
        r"(numpy|np|fmpy|pythonfmu|pythonfmu3|distributed|dask|pandas|matplotlib|lxml|ecospy|libcosimpy)(\..*)?",
    ),
    # a dataclass signature shows its field annotations as the quoted strings of
    # ``from __future__ import annotations``, which are not names
    ("py:class", r"'.*"),
    (
        "py:class",
        r"(Path|callable|optional|sequence|iterable|int|float|str|bool|bytes|dict|list|tuple|None)",
    ),
]
