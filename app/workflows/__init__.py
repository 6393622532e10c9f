"""The use cases, one module each, shared by every front end (CLI, TUI, demo, bench scripts).

A workflow takes the profile, the :class:`~app.workflows.paths.Paths` (data, models, trials roots), a
cancel event and a progress callback, and returns a result dataclass; the front ends parse input, call
it and present the result. P0 and dataset files live here too (storage, not control).
"""
