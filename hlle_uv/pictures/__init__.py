"""Pictures: the rasterizer, the UV plot and the rendered preview."""
