"""`kgrl eval` (scaffold: replaced by the module's owner)."""


def add_arguments(parser) -> None:
    pass


def main(args) -> int:
    raise NotImplementedError("kgrl eval is not implemented yet")
