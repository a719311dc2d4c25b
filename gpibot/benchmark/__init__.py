"""`gpibot bench`: the loop's host time per stage, and replay throughput."""
