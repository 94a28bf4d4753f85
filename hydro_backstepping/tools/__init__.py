"""What runs, records and reports a trial: trial runner, bag recorder, report, offline twin."""
