<?xml version="1.0" encoding="UTF-8"?>
<nodes>
    <node id="start" x="0.00" y="0.00" type="priority"/>
    <node id="end" x="1000.00" y="0.00" type="priority"/>
</nodes>
