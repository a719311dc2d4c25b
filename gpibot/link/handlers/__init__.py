"""pyserial URL handlers (``protocol_<scheme>`` modules) registered by gpibot.link."""
