"""Scene renderer, presets and synthetic sessions: images with known truth."""
