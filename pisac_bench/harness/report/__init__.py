"""The report wing: tables, curves and files of run records; tracking and verification."""
