"""gpibot: a camera-in-the-loop bridge that runs a GPI observer-based controller for a Boe-Bot."""

__version__ = "0.1.0"
