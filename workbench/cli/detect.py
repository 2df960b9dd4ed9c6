"""Placeholder until this command group lands (owned by its issue)."""


def register(sub) -> None:
    pass
