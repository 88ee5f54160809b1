"""`kgrl demos` (scaffold: replaced by the module's owner)."""


def add_arguments(parser) -> None:
    pass


def main(args) -> int:
    raise NotImplementedError("kgrl demos is not implemented yet")
