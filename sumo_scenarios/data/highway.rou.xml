<?xml version="1.0" encoding="UTF-8"?>
<routes>
    <route id="course" edges="road"/>
    <vehicle id="ego" type="ego" route="course" depart="0.00" departPos="5.00" departLane="2" departSpeed="25.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh000" type="other" route="course" depart="0.00" departPos="43.180" departLane="0" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh001" type="other" route="course" depart="0.00" departPos="49.533" departLane="4" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh002" type="other" route="course" depart="0.00" departPos="51.848" departLane="1" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh003" type="other" route="course" depart="0.00" departPos="88.364" departLane="4" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh004" type="other" route="course" depart="0.00" departPos="91.391" departLane="2" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh005" type="other" route="course" depart="0.00" departPos="121.424" departLane="3" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh006" type="other" route="course" depart="0.00" departPos="177.467" departLane="4" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh007" type="other" route="course" depart="0.00" departPos="192.500" departLane="0" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh008" type="other" route="course" depart="0.00" departPos="200.085" departLane="3" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh009" type="other" route="course" depart="0.00" departPos="254.038" departLane="4" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh010" type="other" route="course" depart="0.00" departPos="260.587" departLane="2" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh011" type="other" route="course" depart="0.00" departPos="275.104" departLane="0" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh012" type="other" route="course" depart="0.00" departPos="296.144" departLane="1" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh013" type="other" route="course" depart="0.00" departPos="299.804" departLane="3" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
    <vehicle id="veh014" type="other" route="course" depart="0.00" departPos="319.710" departLane="0" departSpeed="20.00" arrivalPos="max" insertionChecks="none"/>
</routes>
