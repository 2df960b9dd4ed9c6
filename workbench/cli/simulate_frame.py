"""Placeholder until this command lands (owned by its issue)."""


def register(sub) -> None:
    pass
