"""Stereo video over WebRTC: sources, the shared encode pipeline, tracks, signaling."""
