"""Results pages and reports built from run directories (report, baselines, VISTA, models, data sets)."""
