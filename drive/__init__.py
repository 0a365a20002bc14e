"""Motor drive control over CAN with adaptive friction compensation without velocity measurement."""

__version__ = "0.1.0"
