"""vprtool.report"""
