"""The core: state-space models, frequency responses, frequency data and the engine's errors."""
