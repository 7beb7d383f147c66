"""The report wing: reads the store back into tables, claims and figures."""
