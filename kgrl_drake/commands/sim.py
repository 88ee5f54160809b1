"""`kgrl sim` (scaffold: replaced by the module's owner)."""


def add_arguments(parser) -> None:
    pass


def main(args) -> int:
    raise NotImplementedError("kgrl sim is not implemented yet")
