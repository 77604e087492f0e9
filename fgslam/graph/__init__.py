"""The factor-graph backend: keys, options, graph builder, batch and iSAM2 backends."""
