"""Widgets of the operator UI: they draw what the session reports and never touch a device."""
