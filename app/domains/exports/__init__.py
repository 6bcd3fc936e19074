"""Files out: model and measurement exports, discrete-time controllers with C code."""
