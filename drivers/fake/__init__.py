"""Wire-level fakes: they stand in for hardware and speak the real protocols, over
pseudo-terminals (serial devices) or python-can's ``virtual`` bus (CAN)."""

__all__: list[str] = []
