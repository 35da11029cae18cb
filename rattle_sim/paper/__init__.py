"""The paper's result tables (Yoon & Kim 2015, Tables 4, 6 and 8) beside the model's cells."""
