"""Frame sources: every source delivers the same ``DepthFrame``s."""
