"""The operator's terminal UI (Textual). ``python -m app`` opens it on the default twin profile.

- :mod:`app.ui.session`: ``Session`` owns the cell, the stop latch and the jobs (no Textual).
- :mod:`app.ui.workflows`, :mod:`app.ui.trials_flow`: the Teach/Collect/Train/Trials jobs, calling the
  same functions as the CLI.
- :mod:`app.ui.app`: ``OperatorApp``, the Textual app; panes in :mod:`app.ui.screens`, widgets in
  :mod:`app.ui.widgets`.
"""
