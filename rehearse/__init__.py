"""rehearse: make dance shows on the music's measures."""

__version__ = "0.1.0"
