"""vprtool.io"""
