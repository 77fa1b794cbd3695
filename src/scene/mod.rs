//! Procedural ground-truth scenes (RON files in `scenes/`) and their exact reference renderer.
