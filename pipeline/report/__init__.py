"""QA reports, releases and pack comparison: ``coefpack report``, ``release``, ``diff``.

* :mod:`.report` renders one self-contained HTML page (figures embedded as
  PNG) and a machine-readable ``qa.json`` from a pack's QA documents.
* :mod:`.release` copies a verified build into ``fits/releases/<campaign>/<version>/``.
* :mod:`.diff` says which coefficients and surfaces changed between two packs.

See docs/qa.md.
"""
