"""The documentation's machinery: real-output blocks regenerated and checked, reference tables."""
