"""hexagen's proof stage: the generated C compiled, compared and flown against a truth plant."""
