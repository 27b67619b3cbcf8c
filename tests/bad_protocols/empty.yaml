# ERROR-LINE: empty
