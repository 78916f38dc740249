"""vprtool.sim"""
