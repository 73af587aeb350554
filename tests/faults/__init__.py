"""The fault-injection suite (issue 15): every fault ends in one clear line."""
