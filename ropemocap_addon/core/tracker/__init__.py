"""The rope tracker (thesis chapter 3 and our default method)."""
