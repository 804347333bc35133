# report — paper-style tables and pictures (trishift-report).
kind: report
form: folder
required: [report.md, report.csv, report.html]
files:
  report.md: the tables in Markdown
  report.csv: "one line per cell: table, direction, method, metric, value, lo, hi, n, step, key"
  report.html: the tables and the grid images; links are relative, so the folder opens offline
  images/: the grid images the page shows
