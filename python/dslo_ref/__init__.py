"""dslo_ref: the PyTorch reference of DSLO (docs/layer_graph.md), its weights file
(weights_format.md), the exporter and the golden vectors the C++ engine is tested against."""
