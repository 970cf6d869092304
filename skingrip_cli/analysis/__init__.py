"""The study's analysis (paper Section V): plain functions over the exported tables.

``statistics`` holds the pure statistics (selection of trials, pairing, Wilcoxon signed-rank with
effect size, medians and IQRs, radar-chart areas); ``summary`` builds summary.json and summary.md
from the tables the export wrote; ``figures`` draws the paper's figures (matplotlib, imported only
when plotting).
"""
