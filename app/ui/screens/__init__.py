"""The panes of the operator UI (one per workflow) and its modal dialogs."""
