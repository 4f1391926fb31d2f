"""The report's document model (:mod:`.document`: one set of blocks rendered to Markdown and
HTML, in pages) and the figure style every stage draws with (:mod:`.figstyle`)."""
