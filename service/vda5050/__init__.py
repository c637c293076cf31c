"""VDA 5050 vehicles supervised over MQTT: their messages, orders and live state."""
