"""Reports and figures: tables beside the published numbers, heat maps."""
