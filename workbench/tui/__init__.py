"""The Textual terminal UI: :class:`workbench.tui.app.WorkbenchApp`."""


def __getattr__(name):
    # Import lazily so that `workbench --help` does not pay for Textual.
    if name == "WorkbenchApp":
        from workbench.tui.app import WorkbenchApp
        return WorkbenchApp
    raise AttributeError(name)
