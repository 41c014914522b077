"""``mcadas adas build|verify|synthesize|simulate`` (placeholder until implemented)."""


def register(adas_parser, sub) -> None:
    pass
