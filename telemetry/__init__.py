"""Telemetry: message encoding and sinks. Depends on neither ``fsw`` nor ``sim``."""
