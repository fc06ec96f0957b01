"""Results and reporting: the output files (``outputs.py``: atomic writes, Parquet, provenance),
``report.md`` (``report.py``), the figures (``figures.py``, ``figure_style.py``), the seed's
tables and claims (``reproduction.py``, ``claims.py``)."""
