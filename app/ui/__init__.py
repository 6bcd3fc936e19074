"""Browser design sessions under ``/ui/``: server-rendered pages, plain ES modules, Plotly.js."""
