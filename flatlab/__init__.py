"""flatlab: differential flatness for differential-drive robots."""
