"""The run wing: from a validated grid to runs recorded in the store."""
