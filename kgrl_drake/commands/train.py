"""`kgrl train` (scaffold: replaced by the module's owner)."""


def add_arguments(parser) -> None:
    pass


def main(args) -> int:
    raise NotImplementedError("kgrl train is not implemented yet")
