"""Backend implementations. Each subpackage is imported only when its backend is requested."""
