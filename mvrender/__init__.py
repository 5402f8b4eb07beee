"""mvrender: turn a drum part (MIDI) and its audio into a path-traced music video of a 3D drummer."""

__version__ = "0.1.0"
