"""vprtool.pipeline"""
