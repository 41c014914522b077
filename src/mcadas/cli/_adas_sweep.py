"""``mcadas adas sweep|plot|evaluate`` (placeholder until implemented)."""


def register(adas_parser, sub) -> None:
    pass
