"""Command-line tools of the bag workflow: iso_record, iso_replay, iso_rerun, iso_analyze."""
