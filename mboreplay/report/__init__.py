"""Reports: Fig. 6, Fig. 8, Tables I and II and the rest as one self-contained HTML page.

The only part of mboreplay that draws (matplotlib, Agg) and writes HTML. The numbers come from
the library (`mboreplay.performance`, `mboreplay.outcome`, `mboreplay.tables`, events, check);
`build.build_report` runs them over the logs and writes the page, its figures and their data.
"""
